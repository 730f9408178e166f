"""Continuous (VLN-CE) env speed: the library's batched env vs a per-agent Python loop, one run.

Workload: B agents run episodes of a few generated houses (mixed in one batch; 8 start/goal
pairs per house, so both versions hold every goal's geodesic field after one warm-up pass) and
take random actions (forward, left, right, and STOP with probability 1/40); finished agents
restart through masked resets, which are timed with the steps. The reference is the same env
with motion, goal distances and placement done one agent at a time, as the env did before it
was vectorized (a placement recomputed every agent's distance: O(B^2) per full reset). Prints,
per batch size, agent-steps/s of both, a full reset's milliseconds, and their ratios.

    python benchmarks/bench_continuous.py [--houses 4] [--batch 1 8 64 256] [--steps 200] [--repeats 3]

With ``--egocentric`` it times INTUIT-VLNCE's observation side instead, side by side in one run
at one batch size: agent-steps/s with observations off, with egocentric RGB-D rendered and
encoded every step (exact poses), and through the pose-lattice cache cold (first visit) and warm
(the same walk again); render and encode milliseconds per view; and the Geist's look-ahead (I
oracle steps of a blind copy, nothing rendered) per batch step as a fraction of a rendered step.

    python benchmarks/bench_continuous.py --egocentric [--houses 2] [--batch 8] [--steps 30] [--lookahead 15]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from vlnkit.datasets.episode import ContinuousInfo, Episode
from vlnkit.envs.continuous import ContinuousEnv, matterport_to_habitat
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.navgraph import storey_maps
from vlnkit.scenes.procedural.occupancy import OccupancyMap


class PerAgentEnv(ContinuousEnv):
    """The reference: motion, goal distances and placement one agent at a time."""

    def _occ(self, b: int) -> OccupancyMap:
        return self.backend.maps[self.keys[self._map[b]]]  # type: ignore[attr-defined]

    def _forward(self, rows: np.ndarray) -> None:
        for b in rows.tolist():
            x, y, hit = self._occ(b).move(float(self._xy[b, 0]), float(self._xy[b, 1]),
                                          float(self._heading[b]), self.config.forward_step)
            self._xy[b] = (x, y)
            self._collisions[b] += hit

    def _distances(self, rows: np.ndarray) -> np.ndarray:
        out = np.zeros(len(rows))
        for k, b in enumerate(rows.tolist()):
            if not np.isnan(self._goal[b, 0]):
                occ = self._occ(b)
                field = occ.geodesic_from(tuple(self._goal[b]))
                out[k] = field[occ.nearest_cell(*self._xy[b])]
        return out

    def _place(self, rows: np.ndarray, floors: np.ndarray, pos: np.ndarray, heading: np.ndarray,
               goal: np.ndarray) -> None:
        for k, b in enumerate(rows.tolist()):
            one = np.array([b])
            super()._place(one, floors[k : k + 1], pos[k : k + 1], heading[k : k + 1], goal[k : k + 1])
            self._distances(np.arange(self.batch_size))  # the old placement's all-agent recompute


def world(n: int) -> tuple[dict[tuple[str, int], OccupancyMap], list[Episode]]:
    """Ground-floor maps of ``n`` generated houses and 8 random episodes on each."""
    maps: dict[tuple[str, int], OccupancyMap] = {}
    episodes: list[Episode] = []
    rng = np.random.default_rng(0)
    for seed in range(n):
        house = generate_house(seed)
        occ = storey_maps(house)[0]
        maps[(house.scan, 0)] = occ
        cells = np.argwhere(occ.navigable)
        for _ in range(8):
            (si, sj), (gi, gj) = cells[rng.integers(0, len(cells), 2)]
            start, goal = occ.to_world(si, sj), occ.to_world(gi, gj)
            k = len(episodes)
            info = ContinuousInfo(
                episode_id=k, trajectory_id=k, scene_id=f"mp3d/{house.scan}/{house.scan}.glb",
                start_position=matterport_to_habitat((float(start[0]), float(start[1]), 0.0)),
                start_rotation=(0.0, 0.0, 0.0, 1.0), goal_radius=3.0, reference_path=(),
                goal_position=matterport_to_habitat((float(goal[0]), float(goal[1]), 0.0)))
            episodes.append(Episode(instr_id=str(k), scan=house.scan, instruction="go", heading=0.0,
                                    path=(), goal=None, continuous=info))
    return maps, episodes


def run(env: ContinuousEnv, steps: int, seed: int) -> tuple[float, float]:
    """(agent-steps/s over ``steps`` steps with masked restarts, ms of one full reset)."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(ContinuousEnv.FORWARD, ContinuousEnv.RIGHT + 1, (steps, env.batch_size))
    actions[rng.random(actions.shape) < 1 / 40] = ContinuousEnv.STOP
    env.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        obs, *_ = env.step(a)
        if obs["done"].any():
            env.reset(options={"mask": obs["done"]})
    rate = steps * env.batch_size / (time.perf_counter() - start)
    start = time.perf_counter()
    env.reset()
    return rate, 1000 * (time.perf_counter() - start)


def walk(env: ContinuousEnv, episodes: list[Episode], steps: int, seed: int) -> float:
    """Agent-steps/s of ``steps`` random steps (no STOP) from the first B episodes' starts."""
    actions = np.random.default_rng(seed).integers(ContinuousEnv.FORWARD, ContinuousEnv.RIGHT + 1,
                                                   (steps, env.batch_size))
    start = time.perf_counter()
    env.reset(options={"episodes": episodes[: env.batch_size]})
    for a in actions:
        env.step(a)
    return steps * env.batch_size / (time.perf_counter() - start)


def bench_egocentric(args: argparse.Namespace) -> None:
    """Observations off / exact / lattice cold / lattice warm, per-view costs, and the Geist's share."""
    import torch

    from vlnkit.envs.depth_encoder import DepthEncoder
    from vlnkit.envs.egocentric import EgocentricConfig, EgocentricObservation, RgbEncoder
    from vlnkit.envs.oracles import ContinuousOracle, geist_targets

    torch.set_num_threads(1)
    maps, episodes = world(args.houses)
    houses = {h.scan: h for h in (generate_house(seed) for seed in range(args.houses))}
    episodes = episodes[::8] + [e for k, e in enumerate(episodes) if k % 8]  # one per house first
    b, rgb, depth = args.batch[0], RgbEncoder(), DepthEncoder()
    plain = ContinuousEnv(maps, episodes, batch_size=b, max_steps=500)
    walk(plain, episodes, args.steps, 0)  # warm-up: the goals' geodesic fields
    off = walk(plain, episodes, args.steps, 0)
    exact = EgocentricObservation(houses, depth, EgocentricConfig(lattice=0.0), rgb=rgb)
    on = walk(ContinuousEnv(maps, episodes, batch_size=b, max_steps=500, builders=[exact]), episodes,
              args.steps, 0)
    cached = EgocentricObservation(houses, depth, EgocentricConfig(), rgb=rgb)
    env = ContinuousEnv(maps, episodes, batch_size=b, max_steps=500, builders=[cached])
    cold = walk(env, episodes, args.steps, 0)
    warm = walk(env, episodes, args.steps, 0)
    poses = [(e.scan, np.array([e.continuous.start_position[0], -e.continuous.start_position[2], 1.25]), 0.0)
             for e in episodes[:b] if e.continuous is not None]  # Habitat -> Matterport, camera 1.25 m up
    t = time.perf_counter()
    exact.render_encode(poses)
    per_view = 1000 * (time.perf_counter() - t) / b
    obs, _ = env.reset(options={"episodes": episodes[:b]})
    oracle = ContinuousOracle("shortest", env.backend, env.keys)
    progress = oracle.start(episodes[:b])
    t = time.perf_counter()
    for _ in range(args.steps):
        geist_targets(env, oracle, obs, progress, args.lookahead)
        oracle._memo.clear()  # a fresh pose every time: no memo hits, the worst case
    geist_ms = 1000 * (time.perf_counter() - t) / args.steps
    rendered_ms = 1000 * b / on
    print(f"batch {b}, {args.steps} steps, {args.houses} houses, 96x96 px RGB-D")
    print(f"{'observations':<34} {'agent-steps/s':>14}")
    for name, rate in (("off", off), ("exact poses (render+encode)", on), ("lattice cache, cold", cold),
                       ("lattice cache, warm", warm)):
        print(f"{name:<34} {rate:>14,.1f}")
    print(f"render + encode one view (batched {b}): {per_view:.1f} ms; lattice renders {cached.renders} "
          f"of {cached.lookups} lookups")
    print(f"Geist look-ahead I={args.lookahead} per batch step: {geist_ms:.1f} ms = "
          f"{geist_ms / rendered_ms:.2f} of a rendered batch step ({rendered_ms:.1f} ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--houses", type=int, default=4)
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 64, 256])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3, help="Runs of each; the best is printed.")
    parser.add_argument("--egocentric", action="store_true", help="Time observations and the look-ahead.")
    parser.add_argument("--lookahead", type=int, default=15, help="I, the Geist's steps (with --egocentric).")
    args = parser.parse_args()
    if args.egocentric:
        bench_egocentric(args)
        return
    maps, episodes = world(args.houses)
    for cls in (ContinuousEnv, PerAgentEnv):  # warm-up: every goal's field, every nearest-cell table
        cls(maps, episodes, batch_size=len(episodes)).reset()
    print(f"{'batch':>6} {'batched steps/s':>16} {'per-agent steps/s':>18} {'ratio':>6} "
          f"{'reset ms':>9} {'per-agent ms':>13} {'ratio':>6}")
    for b in args.batch:
        fast, slow = (0.0, math.inf), (0.0, math.inf)
        for _ in range(args.repeats):  # alternate the two, keep each one's best (the machine is shared)
            f = run(ContinuousEnv(maps, episodes, batch_size=b, max_steps=500), args.steps, seed=0)
            s = run(PerAgentEnv(maps, episodes, batch_size=b, max_steps=500), args.steps, seed=0)
            fast, slow = (max(fast[0], f[0]), min(fast[1], f[1])), (max(slow[0], s[0]), min(slow[1], s[1]))
        print(f"{b:>6} {fast[0]:>16,.0f} {slow[0]:>18,.0f} {fast[0] / slow[0]:>5.1f}x "
              f"{fast[1]:>9.2f} {slow[1]:>13.2f} {slow[1] / max(fast[1], 1e-9):>5.1f}x")
    print(f"({args.houses} houses, {len(episodes)} episodes, {args.steps} steps per batch size; "
          "step ratio: batched / per-agent, reset ratio: per-agent / batched)")


if __name__ == "__main__":
    main()
