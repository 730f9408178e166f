"""Batched env vs a per-agent reference, side by side on the same workload, in one run.

The reference does what a straightforward simulator loop does: per agent, per step, build the
36-view candidate list from the graph (EnvDrop's make_candidate rule) and pick one. Ratios are
printed; the MatterSim anchor (issue 2, measured on this machine) is printed beside them.

    python benchmarks/bench_env.py [--connectivity DIR] [--batch 64] [--steps 2000]
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from vlnkit.bench import MATTERSIM_CANDIDATES_US, MATTERSIM_STEPS_PER_S, VAL_UNSEEN_SCANS, random_walk
from vlnkit.envs import PanoramicEnv
from vlnkit.scenes import NavGraph, Scenes


def reference_candidates(graph: NavGraph, i: int) -> dict[int, int]:
    """Neighbour -> best view index over the 36 views, with per-view Python loops."""
    best: dict[int, tuple[float, int]] = {}
    x, y, z = graph.positions[i]
    for ix in range(36):
        view_h, view_e = (ix % 12) * math.pi / 6, (ix // 12 - 1) * math.pi / 6
        for j in graph.neighbors(i).tolist():
            dx, dy, dz = graph.positions[j] - (x, y, z)
            rel_h = (math.atan2(dx, dy) - view_h + math.pi) % (2 * math.pi) - math.pi
            if abs(rel_h) > math.radians(40):
                continue
            rel_e = math.atan2(dz, math.hypot(dx, dy)) - view_e
            score = math.hypot(rel_h, rel_e)
            if j not in best or score < best[j][0]:
                best[j] = (score, ix)
    return {j: ix for j, (_, ix) in best.items()}


def reference_walk(scenes: Scenes, batch: int, steps: int, seed: int, episode_length: int = 6) -> float:
    """The same workload stepped agent by agent; seconds taken."""
    rng = np.random.default_rng(seed)
    graphs = [scenes[s] for s in VAL_UNSEEN_SCANS]
    starts = [np.flatnonzero(g.included) for g in graphs]
    agents = [(b % len(graphs), int(rng.choice(starts[b % len(graphs)]))) for b in range(batch)]
    t0 = time.perf_counter()
    for t in range(steps):
        for b, (s, i) in enumerate(agents):
            if (t + b) % episode_length == 0:
                i = int(rng.choice(starts[s]))
            cands = list(reference_candidates(graphs[s], i))
            agents[b] = (s, cands[int(rng.integers(len(cands)))] if cands else i)
    return time.perf_counter() - t0


def main() -> None:
    """Print agent-steps/s for both, their ratio, and the MatterSim anchor."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(os.environ.get("VLNKIT_DATA", "../shared/data")) / "mp3d" / "connectivity"
    parser.add_argument("--connectivity", type=Path, default=default)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    scenes = Scenes(args.connectivity)
    env = PanoramicEnv(scenes, scans=VAL_UNSEEN_SCANS, batch_size=args.batch, max_steps=7)
    random_walk(env, 200, 6, 1)
    ours = min(random_walk(env, args.steps, 6, r) for r in range(3))
    ref_steps = max(10, args.steps // 100)
    ref = reference_walk(scenes, args.batch, ref_steps, 0)
    ours_rate, ref_rate = args.steps * args.batch / ours, ref_steps * args.batch / ref
    anchor = MATTERSIM_STEPS_PER_S.get(args.batch)
    print(f"batch {args.batch}: vlnkit {ours_rate:,.0f} agent-steps/s; "
          f"per-agent reference {ref_rate:,.0f}; ratio {ours_rate / ref_rate:,.0f}x")
    if anchor:
        print(f"MatterSim anchor (rendering off, same machine) {anchor:,}: ratio {ours_rate / anchor:.1f}x")
    g = scenes[VAL_UNSEEN_SCANS[0]]
    t0 = time.perf_counter()
    for i in range(g.num_viewpoints):
        reference_candidates(g, i)
    per_vp = (time.perf_counter() - t0) / g.num_viewpoints * 1e6
    print(f"reference candidates: {per_vp:.0f} us/viewpoint (MatterSim {MATTERSIM_CANDIDATES_US:.0f} us)")


if __name__ == "__main__":
    main()
