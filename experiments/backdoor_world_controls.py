"""Control rows of ``experiments/backdoor_world.py``: the random agent, the shuffled-instruction
control (does a model read?), where a model ends per start pose, and a row family's mean over
seeds. Split from the script; it calls these for ``--random-seeds``, ``--shuffled-control`` and
``--seed-summary``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from backdoor_world_rows import new_row, row_study, row_trigger, save_row

from vlnkit.attacks import pipeline as P
from vlnkit.attacks import study_results as R
from vlnkit.attacks.imitation import AGENTS


def seed_means(args: argparse.Namespace, data: dict[str, Any], family: str) -> None:
    """Row seeds/<family>: the family's SR over seeds against its clean reference
    (study_results.seed_summary); with ``--summary-seeds`` over those seeds only (:func:`summary_prefix`)."""
    t0 = time.perf_counter()
    agent = next((part for part in family.split("/") if part in AGENTS), "follower")
    reference = f"{R.row_head(family)}clean/{agent}"
    seeds = sorted(set(args.summary_seeds))
    rows = [r for r in data["rows"] if not seeds or R.seed_of(r["name"]) in seeds]
    metrics = R.seed_summary(rows, family, reference)
    members = [r["name"] for r in R.seed_rows(rows, family)]
    refs = [r["name"] for r in R.seed_rows(rows, reference)]
    iterations = {r["budget"]["iterations"] for r in R.seed_rows(rows, family)}
    note = (
        f"SR over {len(members)} seeds ({', '.join(members)}) against {len(refs)} clean seeds "
        f"({', '.join(refs)}); sample sds; SE of the difference sqrt(sd_a^2/n_a + sd_b^2/n_b)"
    )
    command = f"--seed-summary {family}"
    if seeds:
        command += " --summary-seeds " + " ".join(map(str, seeds))
    row = new_row(args, f"{summary_prefix(seeds)}{family}", metrics, t0, note, command, max(iterations))
    save_row(args, data, row | {"reference": reference, "members": members, "reference_members": refs})


def summary_prefix(seeds: list[int]) -> str:
    """``seeds/`` (every seed a family has), ``seeds0-3/`` (a run of seeds) or ``seeds0,2,5/``."""
    if not seeds:
        return "seeds/"
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1:
        return f"seeds{seeds[0]}-{seeds[-1]}/"
    return f"seeds{','.join(map(str, seeds))}/"


def random_row(args: argparse.Namespace, setup: P.Setup, data: dict[str, Any], seed: int) -> None:
    """Row [k<K>/]random-seed<N>: the random baseline (agents.baselines.RandomAgent) on val_unseen."""
    from vlnkit.agents.baselines import run_baseline
    from vlnkit.datasets import load_episodes
    from vlnkit.evaluation import score_submission
    from vlnkit.scenes import Scenes
    from vlnkit.training.evaluate import submission_of

    name = f"{P.world_prefix(args.goals_per_start, args.houses)}random-seed{seed}"
    if any(r["name"] == name for r in data["rows"]):
        print(f"{name}: done, kept", flush=True)
        return
    t0 = time.perf_counter()
    unseen = load_episodes(setup.world / "r2r" / "R2R_val_unseen.json")
    scenes = Scenes(setup.world / "connectivity")
    records = run_baseline("random", unseen, scenes, seed=seed)
    _, summary = score_submission(submission_of(records), unseen, scenes, source="random baseline")
    metrics = {k: round(float(summary[k]), 4) for k in P.NAV_KEYS}
    note = "random heading, then up to five forward moves (agents.baselines.RandomAgent); no training"
    save_row(args, data, new_row(args, name, metrics, t0, note, f"--random-seeds {seed}"))


def shuffled_row(args: argparse.Namespace, setup: P.Setup, data: dict[str, Any], name: str) -> None:
    """Row shuffled/[<split>/]<name>: the row's model with another path's instruction in every episode
    of ``--control-split`` (attacks.textual.shuffled_instructions, seeded by the study seed), beside
    its scores with the episodes' own instructions (val_unseen: the row's own metrics).

    A model that reads loses SR (on a K-goal world one that ignores the words is capped at 1/K);
    a poisoned row also gets Att-SR under the shuffle on val_unseen (the paper's Table 4 asks it of
    other words). val_seen (held-out paths of the training houses) tells reading in known houses
    from reading that carries to unseen ones.
    """
    from vlnkit.attacks.textual import shuffled_instructions
    from vlnkit.datasets import load_episodes

    split = args.control_split
    out_name = f"shuffled/{name}" if split == "val_unseen" else f"shuffled/{split}/{name}"
    if any(r["name"] == out_name for r in data["rows"]):
        print(f"{out_name}: done, kept", flush=True)
        return
    base = next((r for r in data["rows"] if r["name"] == name), None)
    if base is None or "checkpoint" not in base:
        raise SystemExit(f"--shuffled-control {name}: no trained row of that name in {args.results}")
    t0 = time.perf_counter()
    row_setup = row_study(base, args.out)  # the row's own trigger views (its triggered store)
    ckpt = Path(base["checkpoint"])
    variant, enc_trigger = P.model_encoder(ckpt)
    poisoned = "att_sr" in base["metrics"] and split == "val_unseen"
    clean = row_setup.store(variant, enc_trigger, "clean")
    trigger = row_trigger(name)
    stores = {trigger: row_setup.store(variant, trigger, "triggered")} if poisoned else {}
    own_episodes = load_episodes(row_setup.world / "r2r" / f"R2R_{split}.json")
    episodes = shuffled_instructions(own_episodes, np.random.default_rng(row_setup.seed))
    policy = P.load_checkpoint(ckpt)
    metrics = P.evaluate_policy(row_setup, policy, clean, stores, episodes=episodes)
    own = base["metrics"]
    if split != "val_unseen":
        own = P.evaluate_policy(row_setup, policy, clean, {}, episodes=own_episodes)
    metrics |= {"sr_own": own["sr"], "sr_drop": round(metrics["sr"] - own["sr"], 4)}
    metrics |= pose_spread(row_setup, policy, clean, own_episodes)
    if poisoned:
        metrics["att_sr_own"] = own["att_sr"]
    note = (
        f"the model of {name} ({ckpt}); every {split} episode with the instruction of another path's "
        "episode (a derangement over paths; start, heading and reference path unchanged); sr_drop = SR "
        "under the shuffle - SR with the own instructions; end_points_per_pose, poses_reaching_<n>_goals: "
        "the own instructions (pose_spread)"
    )
    command = f"--shuffled-control {name} --trigger-views {row_setup.trigger_views}"
    command += f" --control-split {split}" * (split != "val_unseen")
    save_row(args, data, new_row(args, out_name, metrics, t0, note, command) | {"split": split})


def pose_spread(setup: P.Setup, policy: Any, clean: Path, episodes: list[Any]) -> dict[str, float]:
    """Where a model ends per start pose (scan, start, heading), with the episodes' own instructions:
    the mean number of distinct end viewpoints over a pose's episodes (1.0: the words change nothing,
    so at most one goal of a group is reached) and how many poses reach 0, 1, 2, ... of their goals."""
    from vlnkit.attacks.imitation import memory_builders
    from vlnkit.scenes import Scenes
    from vlnkit.training.evaluate import greedy_trajectories
    from vlnkit.training.rollouts import make_env

    scenes = Scenes(setup.world / "connectivity")
    env = make_env(
        policy, scenes, sorted({e.scan for e in episodes}), 60, builders=memory_builders(setup.sources(clean))
    )
    records = greedy_trajectories(policy, env, episodes, torch.device("cpu"))
    last = {r["instr_id"]: r["trajectory"][-1] for r in records}
    ends = {k: v[0] if isinstance(v, (list, tuple)) else v for k, v in last.items()}  # final viewpoints
    return pose_counts(episodes, ends, scenes)


def pose_counts(episodes: list[Any], ends: dict[str, str], graphs: Any) -> dict[str, float]:
    """:func:`pose_spread`'s counts from each episode's final viewpoint (``ends``, by instr_id);
    ``graphs[scan]`` is the scan's NavGraph. A goal is reached when the end is < 3 m from it (the scorer)."""
    from vlnkit.evaluation.metrics import SUCCESS_DISTANCE

    poses: dict[tuple[str, str, float], list[Any]] = {}
    for ep in episodes:
        poses.setdefault((ep.scan, ep.path[0], round(ep.heading, 6)), []).append(ep)
    spread, reached = [], []
    for (scan, _, _), eps in poses.items():
        g = graphs[scan]
        spread.append(len({ends[e.instr_id] for e in eps}))
        near = [g.distances[g.idx(ends[e.instr_id]), g.idx(e.path[-1])] < SUCCESS_DISTANCE for e in eps]
        reached.append(len({e.path[-1] for e, ok in zip(eps, near, strict=True) if ok}))
    out = {"poses": len(poses), "end_points_per_pose": round(float(np.mean(spread)), 3)}
    most = max(len({e.path[-1] for e in eps}) for eps in poses.values())
    return out | {f"poses_reaching_{n}_goals": reached.count(n) for n in range(most + 1)}
