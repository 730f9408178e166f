"""The env speed workload behind ``vlnkit bench env`` and ``benchmarks/bench_env.py``.

Workload (as the MatterSim anchor was measured): the 11 R2R val_unseen scans; every agent
starts at a random viewpoint and heading and restarts every ``episode_length`` steps
(staggered, so a sixth of the batch restarts each step); each step every agent moves to a
uniformly random candidate; full panoramic observations are built after every reset and step.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from vlnkit.envs import PanoramicEnv, viewpoint_candidates
from vlnkit.scenes import Scenes

VAL_UNSEEN_SCANS = (
    "2azQ1b91cZZ", "8194nk5LbLH", "EU6Fwq7SyZv", "oLBMNvg9in8", "pLe4wQe7qrG", "QUCTc6BB5sX",
    "TbHJrupSAjP", "X7HyMhZNoso", "x8F5xyUWy9e", "Z6MFQCViBuw", "zsNo4HB9uLZ",
)
# Matterport3DSimulator with rendering off on this 2-core machine (issue 2's measurement).
MATTERSIM_STEPS_PER_S = {1: 41_000, 64: 52_000}
MATTERSIM_CANDIDATES_US = 500.0  # building one viewpoint's 36-view candidates


def random_walk(env: PanoramicEnv, steps: int, episode_length: int, seed: int) -> float:
    """Run the workload for ``steps`` batched steps; return the seconds it took."""
    b, rng = env.batch_size, np.random.default_rng(seed)
    pool = env.tables.start_viewpoints()
    starts = pool[rng.integers(0, len(pool), (steps, b))]  # (S, B) drawn up front, like the actions
    heads = rng.integers(0, 12, (steps, b))  # (S, B)
    uniform = rng.random((steps, b))  # (S, B)
    phase = np.arange(b) % episode_length  # (B,) staggered restarts
    masks = [(phase == t) for t in range(episode_length)]  # (B,) bool per step of the cycle
    obs, _ = env.reset(options={"starts": starts[0], "heading_indices": heads[0]})
    t0 = time.perf_counter()
    for t in range(steps):
        m = masks[t % episode_length]
        obs, _ = env.reset(options={"mask": m, "starts": starts[t][m], "heading_indices": heads[t][m]})
        actions = (uniform[t] * obs["candidate_count"]).astype(np.int64)  # (B,) a random candidate
        obs, *_ = env.step(actions)
    return time.perf_counter() - t0


def candidate_lookup_us(env: PanoramicEnv, repeats: int = 20_000, seed: int = 0) -> float:
    """Microseconds to fetch one viewpoint's compiled 36-view candidates."""
    pool = env.tables.start_viewpoints()
    picks = pool[np.random.default_rng(seed).integers(0, len(pool), repeats)].tolist()
    t0 = time.perf_counter()
    for g in picks:
        viewpoint_candidates(env.tables, g)
    return (time.perf_counter() - t0) / repeats * 1e6


def bench_random_walk(
    scenes: Scenes,
    scans: Sequence[str] = VAL_UNSEEN_SCANS,
    *,
    batch: int = 64,
    steps: int = 20_000,
    episode_length: int = 6,
    seed: int = 0,
    repeats: int = 3,
) -> dict[str, Any]:
    """Figures of the workload: best of ``repeats`` runs (this machine's speed varies)."""
    t0 = time.perf_counter()
    env = PanoramicEnv(scenes, scans=scans, batch_size=batch, max_steps=episode_length + 1)
    build_s = time.perf_counter() - t0
    random_walk(env, min(steps, 500), episode_length, seed)  # warm-up
    best = min(random_walk(env, steps, episode_length, seed + r) for r in range(repeats))
    rate = steps * batch / best
    anchor = MATTERSIM_STEPS_PER_S.get(batch)
    lookup = candidate_lookup_us(env)
    return {
        "scans": len(scans),
        "batch": batch,
        "steps": steps,
        "env_build_s": round(build_s, 3),
        "batched_step_us": round(best / steps * 1e6, 2),
        "agent_steps_per_s": round(rate),
        "vs_mattersim": None if anchor is None else round(rate / anchor, 1),
        "candidates_us_per_viewpoint": round(lookup, 3),
        "candidates_vs_mattersim": round(MATTERSIM_CANDIDATES_US / lookup, 1),
    }
