"""Step rate of the continuous (VLN-CE) env: vectorized motion vs a per-agent Python loop, one run.

B agents start at random navigable points of a few generated houses (mixed in one batch)
and take uniformly random moves (forward, left, right; no STOP, so no restarts are timed).
The library's ``ContinuousEnv`` walks all agents of a map in one numpy call; the reference
below is the same env with its forward motion (and goal-distance lookups, idle here: random
starts have no goal) done one agent at a time, as it was before, so the two runs differ only
there. Prints agent-steps/s of both and their ratio.

    python benchmarks/bench_continuous.py [--houses 4] [--batch 64] [--steps 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vlnkit.envs.continuous import ContinuousEnv
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.navgraph import storey_maps
from vlnkit.scenes.procedural.occupancy import OccupancyMap


class PerAgentEnv(ContinuousEnv):
    """The reference: forward motion and goal distances looked up agent by agent."""

    def _forward(self, go: np.ndarray) -> None:
        for b in np.flatnonzero(go).tolist():
            occ = self.maps[self.keys[self._map[b]]]
            x, y, hit = occ.move(float(self._xy[b, 0]), float(self._xy[b, 1]), float(self._heading[b]),
                                 self.config.forward_step)
            self._xy[b] = (x, y)
            self._collisions[b] += hit

    def _distances(self) -> np.ndarray:
        out = np.zeros(self.batch_size)
        for b, field in enumerate(self._fields):
            if field is not None:
                i, j = self.maps[self.keys[self._map[b]]].nearest_cell(*self._xy[b])
                out[b] = field[i, j]
        return out


def maps(n: int) -> dict[tuple[str, int], OccupancyMap]:
    """Ground-floor occupancy maps of ``n`` generated houses."""
    out = {}
    for seed in range(n):
        house = generate_house(seed)
        out[(house.scan, 0)] = storey_maps(house)[0]
    return out


def rate(env: ContinuousEnv, steps: int, seed: int) -> float:
    """Agent-steps per second over ``steps`` batched steps of random moves."""
    rng = np.random.default_rng(seed)
    env.reset(options=env.random_start_options(rng))
    actions = rng.integers(ContinuousEnv.FORWARD, ContinuousEnv.RIGHT + 1, (steps, env.batch_size))
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * env.batch_size / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=4)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    occupancy = maps(args.houses)
    for occ in occupancy.values():
        occ.nearest_cell(0.0, 0.0)  # build each map's nearest-cell table before timing
    rows = {}
    for name, cls in (("vectorized (ContinuousEnv)", ContinuousEnv), ("per-agent loop", PerAgentEnv)):
        rows[name] = rate(cls(occupancy, batch_size=args.batch, max_steps=500), args.steps, seed=0)
    for name, value in rows.items():
        print(f"{name:>28}: {value:>10,.0f} agent-steps/s (batch {args.batch}, {args.houses} houses)")
    print(f"{'ratio':>28}: {rows['vectorized (ContinuousEnv)'] / rows['per-agent loop']:.1f}x")


if __name__ == "__main__":
    main()
