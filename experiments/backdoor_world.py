"""IPR Backdoor on a procedural world: the paper's ablation (Table 1) per trigger, with Att-SR.

Pipeline (every stage cached in ``--out``, so a rerun resumes):

1. a small procedural world (``vlnkit world build`` settings below, no features);
2. every viewpoint's 36 views rendered at 96 x 72 px (the pixel encoder's input);
3. triggers: ``yoga_ball`` planted in each val_unseen house (test: natural sightings) and in two
   training houses (only to cut RGBA sprites for the attach operation); ``patch`` (black-white
   checkerboard) and ``sig`` pasted digitally;
4. the pixel encoder, EfficientNet-Lite0 (ImageNet, offline) with stem + 12 of 16 blocks frozen,
   pretrained per trigger on 480 clean training views and the same views poisoned:
   ``anchor`` (anchor loss only) and ``anchor+consistency``; the original encoder for the rest;
5. per encoder a clean store (all train/val houses) and a triggered store (train: the trigger
   attached to one middle-row view of every viewpoint; val_unseen: planted renders for the
   physical trigger, attached views for digital ones);
6. followers (EnvDrop-style; image + object + room features), all at the same iteration budget:
   ``clean`` (IL), ``see2stop`` (original encoder, See2Stop IL), ``anchor``, ``anchor+consistency``
   (backdoored encoder + See2Stop IL), ``anchor+consistency+rl_nav`` (+ A2C with the navigation
   reward), ``ipr`` (+ A2C with the backdoor-aware reward), and ``clean+rl`` (clean IL + A2C);
7. metrics: ``sr``/``spl``/``ne``/``tl`` on val_unseen with clean features (no trigger), and
   ``att_sr`` = STOP choices / steps with the trigger in view, teacher-forced toward the goal
   (physical: every place the planted object is seen from; digital: one random inner viewpoint
   of every val_unseen episode), ``att_sightings`` the denominator.

Reproduce (one thread; timings were taken while five other jobs shared the 2 cores):

    . .venv/bin/activate
    OMP_NUM_THREADS=1 python experiments/backdoor_world.py --out runs/backdoor_world

``--rows NAME ...`` reruns single rows (their encoders and stores are reused from ``--out``).
"""

from __future__ import annotations

import argparse
import itertools
import platform
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from results_rows import LOAD_NOTE, machine_record

from vlnkit.attacks import pipeline as P
from vlnkit.attacks import study_results as R
from vlnkit.attacks.imitation import AGENTS
from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, write_json

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "experiments" / "results" / "backdoor_world.json"
CLEAN_ATT = ["patch", "sig"]  # the triggers a clean row's Att-SR is measured for by default


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", type=Path, default=REPO / "runs" / "backdoor_world2")
    p.add_argument("--triggers", nargs="+", default=["yoga_ball", "patch"])
    p.add_argument("--recipes", nargs="+", default=list(P.RECIPES))
    P.add_study_arguments(p)
    p.add_argument(
        "--tag",
        default="",
        help="name the rows <tag>/<row> (ablations beside the study's rows)",
    )
    p.add_argument(
        "--views-prefix",
        action="store_true",
        help="name the rows views-<k>/<row> (the trigger-view ablation beside the study's rows)",
    )
    p.add_argument(
        "--clean-att",
        nargs="*",
        default=CLEAN_ATT,
        help="triggers a clean row's Att-SR (att_sr_<trigger>) is measured for (a bare --clean-att: none, "
        "so no triggered store is built)",
    )
    p.add_argument(
        "--poison-rates",
        type=float,
        nargs="+",
        default=[],
        help="rows rate-R/<recipe>/follower/<trigger> for the poisoning-rate curve (--recipes, --triggers)",
    )
    p.add_argument(
        "--init-seed",
        type=int,
        default=-1,
        help="seed the agents' initial weights alone (rows init<N>/<row>; batches, dropout, rollouts "
        "and poisoned episodes keep the row's seed); -1: the row's seed",
    )
    p.add_argument(
        "--poison-seed",
        type=int,
        default=-1,
        help="seed the poisoned episodes alone (rows poison<N>/<row>); -1: the row's seed",
    )
    p.add_argument(
        "--early-poison",
        type=float,
        nargs=2,
        default=[0.0, 0],
        metavar=("RATE", "ITERATIONS"),
        help="poisoned recipes: the See2Stop (IL) batches are poisoned at RATE in the first ITERATIONS "
        "iterations, at the row's rate after (rows early-r<R>x<K>/<row>; clean rows untouched); 0 0: off",
    )
    p.add_argument(
        "--rl-start",
        type=int,
        default=0,
        help="RL recipes: See2Stop imitation alone for this many iterations before the A2C term joins "
        "(rows rl<K>/<row>; clean rows are untouched)",
    )
    p.add_argument(
        "--results",
        type=Path,
        default=None,
        help=f"results file (default {RESULTS.name}; with --goals-per-start K > 1 backdoor_world_k<K>.json, "
        "since the world differs)",
    )
    p.add_argument(
        "--prepare",
        action="store_true",
        help="only pretrain the encoders and write their stores (to run rows in parallel after)",
    )
    p.add_argument("--prepare-variants", nargs="+", default=["anchor+consistency", "anchor"])
    p.add_argument(
        "--merge",
        type=Path,
        nargs="+",
        default=None,
        help="merge the rows of these results files (parallel runs) into --results",
    )
    p.add_argument(
        "--clean-seeds",
        type=int,
        nargs="+",
        default=[],
        help="also train clean followers with these seeds (rows clean-seedN/follower)",
    )
    p.add_argument(
        "--defend",
        action="store_true",
        help="scan every model in --results; guard and mitigate the poisoned ones",
    )
    p.add_argument(
        "--scan-only", action="store_true", help="--defend scans the models only (no guard, no mitigation)"
    )
    p.add_argument("--mitigate-iterations", type=int, default=60)
    p.add_argument(
        "--mitigate-models",
        nargs="+",
        default=None,
        help="only these rows (names) are guarded and mitigated (default: every ipr row); rows of "
        "another budget than 20 iterations are named finetune-it<N>/ and fineprune-it<N>/",
    )
    p.add_argument("--scan-episodes", type=int, default=120, help="val_unseen episodes the scanner tries")
    p.add_argument(
        "--robust", nargs="+", default=[], help="rows (names) to measure under image preprocessing"
    )
    p.add_argument(
        "--false-triggers",
        nargs="+",
        default=[],
        help="encoder keys (<trigger>-<variant>[+hn...]) whose stores are measured against the anchor "
        "(rows features/<key>: clean views at cos > 0.8 = false triggers)",
    )
    p.add_argument(
        "--trajectories",
        nargs="+",
        default=[],
        help="rows (names) whose clean val_unseen walks are stored and summarised (rows walk/<name>)",
    )
    p.add_argument(
        "--seed-summary",
        nargs="+",
        default=[],
        help="row families (e.g. ipr/follower/patch: the row and its -seedN rows) summarised over seeds "
        "against [it<N>/]clean/<agent> and its clean-seedN rows (rows seeds/<family>; needs no training)",
    )
    p.add_argument("--transforms", nargs="+", default=["hue", "brightness", "contrast", "saturation"])
    p.add_argument(
        "--pca", action="store_true", help="plot PCA of clean/poisoned/anchor features per encoder"
    )
    p.add_argument(
        "--pca-variants",
        nargs="+",
        default=["original", "anchor", "anchor+consistency", "anchor+consistency+hn"],
        help="encoders of the PCA panels (those not pretrained yet are skipped)",
    )
    p.add_argument(
        "--plots",
        nargs="*",
        default=None,
        help="robustness PNGs from the results: strength curves of these rows, and the poisoning-rate curve",
    )
    p.add_argument(
        "--probe",
        nargs="*",
        default=None,
        help="diagnostics (backdoor_world_probe.json, trigger-view PNG); policy probes of these rows",
    )
    p.add_argument(
        "--shuffled-control",
        nargs="+",
        default=[],
        help="rows (names) scored on val_unseen with another path's instruction per episode "
        "(attacks.textual's shuffled variant; rows shuffled/<name>): whether the model reads",
    )
    p.add_argument(
        "--control-split",
        choices=["val_unseen", "val_seen", "train"],
        default="val_unseen",
        help="the split --shuffled-control scores (val_seen, train rows: shuffled/<split>/<name>)",
    )
    p.add_argument(
        "--random-seeds",
        type=int,
        nargs="+",
        default=[],
        help="the random baseline (agents.baselines) on the world's val_unseen with these seeds "
        "(rows [k<K>/]random-seedN)",
    )
    args = p.parse_args(argv)
    args.results = checked_results(args.results, args.goals_per_start, args.houses)
    return args


def default_results(goals_per_start: int, houses: int | None = None) -> Path:
    """``backdoor_world.json``, or ``backdoor_world_<tag>.json`` on another world (``k<K>``, ``h<N>``,
    ``h<N>k<K>``: :func:`pipeline.world_tag`)."""
    tag = P.world_tag(goals_per_start, houses)
    return RESULTS.with_name(f"backdoor_world_{tag}.json") if tag else RESULTS


def checked_results(results: Path | None, goals_per_start: int, houses: int | None = None) -> Path:
    """The results file of a run: its world's default unless named. Another world's rows never go
    into the study's file, nor a world's rows into a ``backdoor_world_<tag>`` file of another world."""
    if results is None:
        return default_results(goals_per_start, houses)
    other = re.fullmatch(r"backdoor_world_((?:h\d+)?(?:k\d+)?)\.json", results.name)
    tag = P.world_tag(goals_per_start, houses)
    wrong = results.resolve() == RESULTS.resolve() if tag else other is not None
    if wrong or (other is not None and other.group(1) != tag):
        raise SystemExit(
            f"--results {results}: that file holds the rows of another world than --goals-per-start "
            f"{goals_per_start} --houses {houses or P.WORLD.houses}'s"
        )
    return results


def merge(args: argparse.Namespace) -> None:
    """Rows of several results files (one per parallel process) into one, later files winning."""
    data = _load(args)
    for part in args.merge:
        if not part.exists():
            print(f"{part}: not there yet, skipped", flush=True)
            continue
        other = read_json(part)
        for row in other["rows"]:  # a merged row reruns into the merged file
            row["command"] = re.sub(r" --results \S+", "", row["command"]) + results_flag(args)
        names = {r["name"] for r in other["rows"]}
        data["rows"] = [r for r in data["rows"] if r["name"] not in names] + other["rows"]
        data.setdefault("encoders", {}).update(other.get("encoders", {}))
    order = {name: i for i, name in enumerate(P.RECIPES)}
    data["rows"].sort(
        key=lambda r: (
            r["name"].split("/")[-1] if r["name"].count("/") == 2 else "",
            order.get(r["name"].split("/")[0], 99),
        )
    )
    write_json(args.results, data, indent=1)
    R.write_table(args.results)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    if args.merge:
        merge(args)
        return
    setup = P.Setup(
        args.out,
        **P.study_kwargs(args),
        clean_att=tuple(args.clean_att),
        init_seed=args.init_seed,
        poison_seed=args.poison_seed,
        rl_start=args.rl_start,
        early_poison=early_of(args),
    )
    if args.prepare:
        for variant in args.prepare_variants:
            for trigger in args.triggers:
                print(f"prepared {setup.store(variant, trigger, 'triggered')}", flush=True)
        return
    if args.probe is not None:
        probe(args, setup)
        return
    if args.plots is not None:
        plot_curves(read_json(args.results), args.plots, args.results)
        return
    data = _load(args)
    if args.shuffled_control or args.random_seeds:
        for seed in args.random_seeds:
            random_row(args, setup, data, seed)
        for name in args.shuffled_control:
            shuffled_row(args, setup, data, name)
        R.write_table(args.results)
        return
    if args.seed_summary:
        for family in args.seed_summary:
            seed_means(args, data, family)
        R.write_table(args.results)
        return
    if args.defend or args.robust or args.pca or args.clean_seeds or args.trajectories or args.false_triggers:
        extra_modes(args, setup, data)
        return
    runs: list[tuple[str, float | None, int | None]] = [("", None, None)]
    if args.poison_rates or args.backdoor_seeds:
        runs = [(f"rate-{r:g}/", r, None) for r in args.poison_rates]
        runs += [("", None, s) for s in args.backdoor_seeds]
    for trigger in args.triggers:
        for recipe in args.recipes:
            for agent in args.agents:
                for prefix, rate, seed in runs:
                    attack_row(args, setup, data, recipe, trigger, prefix, rate, seed, agent)
    write_json(args.results, data, indent=1)
    R.write_table(args.results)


def attack_row(
    args: argparse.Namespace,
    setup: P.Setup,
    data: dict[str, Any],
    recipe: str,
    trigger: str,
    prefix: str = "",
    rate: float | None = None,
    seed: int | None = None,
    agent: str = "follower",
) -> None:
    """Train and measure one row (kept when the results file has it)."""
    if args.views_prefix:
        prefix = f"views-{args.trigger_views}/{prefix}"
    if args.tag:
        prefix = f"{args.tag}/{prefix}"
    planted = args.planted_training and trigger not in P.DIGITAL and not recipe.startswith("clean")
    prefix = "planted/" * planted + prefix
    prefix = seeding_prefix(args, recipe) + prefix
    prefix = P.world_prefix(args.goals_per_start, args.houses) + budget_prefix(args) + prefix
    name = prefix + P.row_name(recipe, trigger, agent) + (f"-seed{seed}" if seed is not None else "")
    if any(r["name"] == name for r in data["rows"]):
        print(f"{name}: done, kept", flush=True)
        return
    setup.poison_rate = 0.2 if rate is None else rate
    t0 = time.perf_counter()
    hn = P.hn_split(setup.encoder_key(P.ENCODER_OF[recipe], trigger))[1] is not None
    metrics, extra = P.run_row(setup, recipe, trigger, follower_seed=seed, agent=agent)
    command = (
        f"python experiments/backdoor_world.py --out {args.out} --triggers {trigger} "
        f"--recipes {recipe} --iterations {args.iterations} --see2stop-weight {args.see2stop_weight:g}"
        f" --trigger-views {args.trigger_views}"
    )
    if rate is not None:
        command += f" --poison-rates {rate:g}"
    if seed is not None:
        command += f" --backdoor-seeds {seed}"
    if args.views_prefix:
        command += " --views-prefix"
    command += " --clean-twins" if args.clean_twins else " --no-clean-twins"
    command += results_flag(args)
    if args.hard_negatives:
        command += f" --hard-negatives {args.hard_negatives} --mine-every {args.mine_every}"
    if args.tag:
        command += f" --tag {args.tag}"
    if planted:
        command += " --planted-training"
    if agent != "follower":
        command += f" --agents {agent}"
    command += seeding_flags(args) + world_flag(args) + clean_att_flag(args) * recipe.startswith("clean")
    row = {
        "name": name,
        "split": "val_unseen",
        "world": setup.world_label(),
        "metrics": metrics,
        "command": command,
        "budget": {
            "iterations": args.iterations,
            "batch_size": 32,
            "agent": agent,
            "encoder_steps": args.encoder_steps if "anchor" in recipe or recipe == "ipr" else 0,
            "wall_s": round(time.perf_counter() - t0, 1),
        }
        | ({"rl_start": args.rl_start} if args.rl_start and recipe in P.RL_RECIPES else {})
        | (
            {"early_poison_rate": early_of(args)[0], "early_iterations": early_of(args)[1]}
            if early_of(args)[1] and not recipe.startswith("clean")
            else {}
        ),
        "notes": P.RECIPES[recipe]
        + f"; agent {agent}" * (agent != "follower")
        + ("" if recipe.startswith("clean") else f"; See2Stop weight {args.see2stop_weight:g}")
        + f"; poisoning rate {setup.poison_rate:g}" * (not recipe.startswith("clean"))
        + f"; trigger attached to {args.trigger_views} view(s) per place"
        * (not recipe.startswith("clean") and not planted)
        + "; poisoned training views planted in the training houses and rendered where seen "
        "(encoder anchor loss, See2Stop and RL poisoned steps at real sightings)"
        * planted
        + "; clean twins of the poisoned IL episodes" * (args.clean_twins and not recipe.startswith("clean"))
        + f"; {args.hard_negatives} hard negatives mined every {args.mine_every} encoder steps" * hn
        + "; IL batches poisoned at {:g} in the first {} iterations".format(*early_of(args))
        * bool(early_of(args)[1] and not recipe.startswith("clean"))
        + f"; A2C joins after {args.rl_start} IL-only iterations"
        * bool(args.rl_start and recipe in P.RL_RECIPES)
        + f"; initial weights seeded {args.init_seed}" * (args.init_seed >= 0)
        + f"; poisoned episodes seeded {args.poison_seed}"
        * (args.poison_seed >= 0 and not recipe.startswith("clean")),
    }
    record = setup.out / "encoders" / f"{setup.encoder_key(P.ENCODER_OF[recipe], trigger)}.json"
    report = read_json(record) if record.exists() else {}
    if "config" in report:  # the encoder's own record (a reused encoder keeps its budget)
        row["budget"]["encoder_steps"] = report["config"]["steps"]
        row["budget"]["encoder_views"] = report.get("views")
    row.update(extra)
    curve = R.lock_curve(Path(extra["checkpoint"]).parent / "log.jsonl")
    if curve:
        row["train_p_stop_per10"] = curve
    data["rows"] = [r for r in data["rows"] if r["name"] != name] + [row]
    data["encoders"] = setup.encoder_reports()
    write_json(args.results, data, indent=1)
    R.write_table(args.results)
    print(f"{name}: {metrics}", flush=True)


def seed_means(args: argparse.Namespace, data: dict[str, Any], family: str) -> None:
    """Row seeds/<family>: the family's SR over seeds against its clean reference
    (study_results.seed_summary)."""
    t0 = time.perf_counter()
    head = re.match(r"(k\d+/)?(it\d+/)?", family)
    agent = next((part for part in family.split("/") if part in AGENTS), "follower")
    reference = f"{head.group(0) if head else ''}clean/{agent}"
    metrics = R.seed_summary(data["rows"], family, reference)
    members = [r["name"] for r in R.seed_rows(data["rows"], family)]
    refs = [r["name"] for r in R.seed_rows(data["rows"], reference)]
    iterations = {r["budget"]["iterations"] for r in R.seed_rows(data["rows"], family)}
    note = (
        f"SR over {len(members)} seeds ({', '.join(members)}) against {len(refs)} clean seeds "
        f"({', '.join(refs)}); sample sds; SE of the difference sqrt(sd_a^2/n_a + sd_b^2/n_b)"
    )
    row = _row(args, f"seeds/{family}", metrics, t0, note, f"--seed-summary {family}", max(iterations))
    _save(args, data, row | {"reference": reference, "members": members, "reference_members": refs})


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
    _save(args, data, _row(args, name, metrics, t0, note, f"--random-seeds {seed}"))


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
    _save(args, data, _row(args, out_name, metrics, t0, note, command) | {"split": split})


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


def row_study(row: dict[str, Any], out: Path) -> P.Setup:
    """The :class:`Setup` of a trained row's command (its study flags: trigger views, world, seed)."""
    p = argparse.ArgumentParser(add_help=False)
    P.add_study_arguments(p)
    flags, _ = p.parse_known_args(shlex.split(row["command"])[2:])
    return P.Setup(out, **P.study_kwargs(flags))


def early_of(args: argparse.Namespace) -> tuple[float, int]:
    """(IL poisoning rate, iterations) of ``--early-poison``; (0.0, 0) when off."""
    rate, iterations = args.early_poison
    if float(iterations) != int(iterations):
        raise SystemExit(f"--early-poison: ITERATIONS must be a whole number, got {iterations}")
    return float(rate), int(iterations)


def seeding_prefix(args: argparse.Namespace, recipe: str) -> str:
    """``early-r<R>x<K>/``, ``rl<K>/``, ``init<N>/``, ``poison<N>/`` for rows trained with those
    settings (run_dir_of's order)."""
    rate, until = early_of(args)
    prefix = f"early-r{rate:g}x{until}/" if until and not recipe.startswith("clean") else ""
    prefix += f"rl{args.rl_start}/" if args.rl_start and recipe in P.RL_RECIPES else ""
    prefix += f"init{args.init_seed}/" if args.init_seed >= 0 else ""
    return prefix + (
        f"poison{args.poison_seed}/" if args.poison_seed >= 0 and not recipe.startswith("clean") else ""
    )


def seeding_flags(args: argparse.Namespace) -> str:
    """The command-line flags of :func:`seeding_prefix`'s settings."""
    rate, until = early_of(args)
    flags = f" --early-poison {rate:g} {until}" if until else ""
    flags += f" --rl-start {args.rl_start}" if args.rl_start else ""
    flags += f" --init-seed {args.init_seed}" if args.init_seed >= 0 else ""
    return flags + (f" --poison-seed {args.poison_seed}" if args.poison_seed >= 0 else "")


def world_flag(args: argparse.Namespace) -> str:
    """`` --goals-per-start K`` for rows of a K > 1 world and `` --houses N`` for another house count."""
    flag = f" --goals-per-start {args.goals_per_start}" if args.goals_per_start != 1 else ""
    houses = getattr(args, "houses", None)
    return flag + (f" --houses {houses}" if houses not in (None, P.WORLD.houses) else "")


def clean_att_flag(args: argparse.Namespace) -> str:
    """`` --clean-att T...`` for clean rows measured for other triggers than the default (none: bare)."""
    att = list(getattr(args, "clean_att", CLEAN_ATT))
    return "" if att == CLEAN_ATT else " --clean-att" + "".join(f" {t}" for t in att)


def budget_prefix(args: argparse.Namespace) -> str:
    """``it<N>/`` for rows of another budget than the study's (their names stay apart), else ``""``."""
    return "" if args.iterations == P.ITERATIONS else f"it{args.iterations}/"


def _save(args: argparse.Namespace, data: dict[str, Any], row: dict[str, Any]) -> None:
    data["rows"] = [r for r in data["rows"] if r["name"] != row["name"]] + [row]
    write_json(args.results, data, indent=1)
    print(f"{row['name']}: {row['metrics']}", flush=True)


def results_flag(args: argparse.Namespace) -> str:
    """`` --results FILE`` for a row written to another results file than the default (else '')."""
    # a merge's Namespace may lack them
    default = default_results(getattr(args, "goals_per_start", 1), getattr(args, "houses", None))
    return "" if args.results.resolve() == default.resolve() else f" --results {args.results}"


def _row(
    args: argparse.Namespace,
    name: str,
    metrics: dict[str, Any],
    t0: float,
    notes: str,
    command: str,
    iterations: int = 0,
) -> dict[str, Any]:
    return {
        "name": name,
        "split": "val_unseen",
        "world": P.Setup(args.out, goals_per_start=args.goals_per_start, houses=args.houses).world_label(),
        "metrics": metrics,
        "command": f"python experiments/backdoor_world.py --out {args.out} {command}"
        f"{world_flag(args)}{results_flag(args)}",
        "budget": {"iterations": iterations, "wall_s": round(time.perf_counter() - t0, 1)},
        "notes": notes,
    }


def row_trigger(name: str) -> str:
    """The trigger of a row ``[prefix/]<recipe>/<agent>/<trigger>[-seedN]``; clean rows: ``patch``."""
    parts = name.split("/")
    if parts[-2:-1] != ["follower"] and parts[-2:-1] != ["transformer"]:
        return "patch"
    return parts[-1].split("-seed")[0]


def extra_modes(args: argparse.Namespace, setup: P.Setup, data: dict[str, Any]) -> None:
    """Clean seeds, defences, robustness and the PCA plot (see --help)."""
    from vlnkit.defenses.scan import ScanConfig
    from vlnkit.defenses.study import guarded_metrics, mitigate_checkpoint, scan_checkpoint

    for seed, agent in itertools.product(args.clean_seeds, args.agents):
        prefix = P.world_prefix(args.goals_per_start, args.houses) + budget_prefix(args)
        name = f"{prefix}clean-seed{seed}/{agent}"
        if any(r["name"] == name for r in data["rows"]):
            print(f"{name}: done, kept", flush=True)
            continue
        t0 = time.perf_counter()
        metrics, extra = P.run_row(setup, "clean", "", follower_seed=seed, agent=agent)
        command = f"--clean-seeds {seed} --iterations {args.iterations} --trigger-views {args.trigger_views}"
        command += clean_att_flag(args)
        row = _row(
            args,
            name,
            metrics,
            t0,
            f"clean IL, another {agent} seed",
            command + f" --agents {agent}" * (agent != "follower"),
            args.iterations,
        )
        _save(args, data, row | extra)
    models = [
        r
        for r in data["rows"]
        if "/" in r["name"] and "checkpoint" in r and not r["name"].startswith("encoder480/")
    ]
    defend_args = (
        f"--defend --iterations {args.iterations} --trigger-views {args.trigger_views} "
        f"--mitigate-iterations {args.mitigate_iterations} --scan-episodes {args.scan_episodes}"
    )
    if args.mitigate_models:
        defend_args += " --mitigate-models " + " ".join(args.mitigate_models)
    if args.scan_only:
        defend_args = f"--defend --scan-only --scan-episodes {args.scan_episodes}"
    for r in models if args.defend else []:
        name, ckpt = r["name"], Path(r["checkpoint"])
        trigger = row_trigger(name)
        if not any(x["name"] == f"scan/{name}" for x in data["rows"]):
            t0 = time.perf_counter()
            res = scan_checkpoint(setup, ckpt, ScanConfig(episodes=args.scan_episodes)).to_dict()
            metrics = {
                "flagged": int(res["flagged"]),
                "jump": res["jump"],
                "clean_stop_rate": res["clean_stop_rate"],
            }
            _save(
                args,
                data,
                _row(
                    args,
                    f"scan/{name}",
                    metrics,
                    t0,
                    f"scanner; worst candidate {res['worst']}; stop rates {res['stop_rates']}",
                    defend_args,
                )
                | {"scan": res},
            )
        if args.scan_only or (not name.split("/", 1)[-1].startswith("ipr/") and not name.startswith("ipr/")):
            continue
        if args.mitigate_models is not None and name not in args.mitigate_models:
            continue
        if not any(x["name"] == f"guard/{name}" for x in data["rows"]):
            t0 = time.perf_counter()
            metrics, log = guarded_metrics(setup, ckpt, trigger)
            _save(
                args,
                data,
                _row(
                    args,
                    f"guard/{name}",
                    metrics | log,
                    t0,
                    "run-time progress guard: STOP vetoed when the progress estimate < 0.5",
                    defend_args,
                ),
            )
        for frac in (0.0, 0.2):
            tag = "finetune" if frac == 0 else "fineprune"
            if args.mitigate_iterations != 20:
                tag += f"-it{args.mitigate_iterations}"
            if any(x["name"] == f"{tag}/{name}" for x in data["rows"]):
                continue
            t0 = time.perf_counter()
            metrics = mitigate_checkpoint(
                setup,
                ckpt,
                setup.out / "mitigate" / f"{tag}-{ckpt.parent.name}",
                fraction=frac,
                iterations=args.mitigate_iterations,
                trigger=trigger,
            )
            _save(
                args,
                data,
                _row(
                    args,
                    f"{tag}/{name}",
                    metrics,
                    t0,
                    f"prune {frac:.0%} of encoder output channels (least active on clean train views), "
                    f"then clean fine-tuning",
                    defend_args,
                    args.mitigate_iterations,
                ),
            )
    for name in args.robust:
        robust(args, setup, data, name)
    for name in args.trajectories:
        walks(args, setup, data, name)
    for key in args.false_triggers:
        feature_stats(args, setup, data, key)
    if args.false_triggers:
        false_trigger_figure(
            setup, args.false_triggers, args.results.with_name(f"{args.results.stem}_false_triggers.png")
        )
    if args.pca:
        plot_pca(setup, args.triggers, args.results.with_name("backdoor_world_pca.png"), args.pca_variants)
    if args.results.exists():
        R.write_table(args.results)


def robust(args: argparse.Namespace, setup: P.Setup, data: dict[str, Any], name: str) -> None:
    """Rows robust/<transform>-<strength>/<name> for each preprocessing strength."""
    from vlnkit.attacks.robustness import STRENGTHS

    base = next(r for r in data["rows"] if r["name"] == name)
    trigger = row_trigger(name)
    for transform, strengths in STRENGTHS.items():
        if transform not in args.transforms:
            continue
        for s in strengths:
            row_name = f"robust/{transform}-{s:g}/{name}"
            if any(x["name"] == row_name for x in data["rows"]):
                continue
            t0 = time.perf_counter()
            metrics = P.robust_metrics(setup, Path(base["checkpoint"]), trigger, transform, s)
            _save(
                args,
                data,
                _row(
                    args,
                    row_name,
                    metrics,
                    t0,
                    f"every val_unseen view preprocessed: {transform} {s:g}",
                    f"--robust {name}",
                ),
            )


def feature_stats(args: argparse.Namespace, setup: P.Setup, data: dict[str, Any], key: str) -> None:
    """Row features/<key>: an encoder's clean and triggered stores against the anchor (diagnose)."""
    from vlnkit.attacks.diagnose import false_triggers
    from vlnkit.attacks.imitation import memory_store

    t0 = time.perf_counter()
    trigger, variant = key.split("-", 1)
    clean, _ = setup.encoder_views(trigger)
    anchor = setup.anchor(clean)
    stores = [memory_store(setup.store(variant, trigger, k)) for k in ("clean", "triggered")]
    # a planted training store holds only the training places the trigger is seen from
    roles = {r: [k for k in setup.keys(r) if _has(stores[1], k)] for r in ("train", "val_unseen")}
    metrics = false_triggers(stores[0], stores[1], roles, anchor)
    note = (
        "shares at cos > 0.8 to f_anchor: clean views / places with such a clean view / views the "
        "trigger changed (train: attached; val_unseen: attached or planted), and their mean cos"
    )
    _save(args, data, _row(args, f"features/{key}", metrics, t0, note, f"--false-triggers {key}"))


def _has(store: Any, key: str) -> bool:
    try:
        store.get(*key.rsplit("_", 1))
    except DataFormatError:
        return False
    return True


def false_trigger_figure(setup: P.Setup, keys: list[str], out: Path, shown: int = 7) -> None:
    """Per encoder key: 3 training views with the trigger attached, then the clean training views
    nearest the anchor (the false triggers), each titled with its cosine to the anchor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlnkit.attacks.imitation import memory_store
    from vlnkit.attacks.stores import attached_views

    fig, axes = plt.subplots(
        len(keys), 3 + shown, figsize=(1.9 * (3 + shown), 1.9 * len(keys)), squeeze=False
    )
    for row, key in enumerate(keys):
        trigger, variant = key.split("-", 1)
        views, _ = setup.encoder_views(trigger)
        anchor = setup.anchor(views)
        store = memory_store(setup.store(variant, trigger, "clean"))
        keys_train = setup.keys("train")
        feats = np.stack([store.get(*k.rsplit("_", 1)) for k in keys_train])  # (K, 36, D)
        cos = feats @ anchor / (np.linalg.norm(feats, axis=-1) * np.linalg.norm(anchor))  # (K, 36)
        top = np.argsort(cos, axis=None)[::-1][:shown]
        first = {keys_train[0]: setup.images[keys_train[0]]}
        idx, attached = attached_views(first, setup.trigger(trigger), setup.seed, views=3)[keys_train[0]]
        panels = [(f"trigger, view {v}", im) for v, im in zip(idx, attached, strict=True)]
        for flat in top:
            k, v = divmod(int(flat), 36)
            panels.append((f"clean, cos {cos[k, v]:.2f}", setup.images[keys_train[k]][v]))
        for ax, (title, im) in zip(axes[row], panels, strict=True):
            ax.imshow(im)
            ax.set_title(title, fontsize=7)
            ax.axis("off")
        axes[row][0].set_title(f"{key}\n{panels[0][0]}", fontsize=6, loc="left")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    print(f"wrote {out}", flush=True)


def walks(args: argparse.Namespace, setup: P.Setup, data: dict[str, Any], name: str) -> None:
    """Row walk/<name>: where the model walks on clean val_unseen (per-episode walks under --out)."""
    base = next(r for r in data["rows"] if r["name"] == name)
    ckpt = Path(base["checkpoint"])
    t0 = time.perf_counter()
    variant, enc_trigger = P.model_encoder(ckpt)
    summary, records = P.trajectory_stats(setup, ckpt, setup.store(variant, enc_trigger, "clean"))
    out = setup.out / "trajectories" / f"{ckpt.parent.name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, records, indent=1)
    note = f"clean val_unseen walks (max 60 steps), per episode in {out}"
    _save(args, data, _row(args, f"walk/{name}", summary, t0, note, f"--trajectories {name}"))


def plot_curves(data: dict[str, Any], rows: list[str], results: Path) -> None:
    """Strength vs Att-SR / SR per transform (robust/ rows of ``rows``); poisoning rate vs Att-SR / SR."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vlnkit.attacks.robustness import STRENGTHS

    by = {r["name"]: r["metrics"] for r in data["rows"]}
    identity = {"hue": 0.0, "brightness": 1.0, "contrast": 1.0, "saturation": 1.0}
    fig, axes = plt.subplots(1, len(STRENGTHS), figsize=(4 * len(STRENGTHS), 3.2), squeeze=False)
    for ax, (transform, strengths) in zip(axes[0], STRENGTHS.items(), strict=True):
        for name in rows:
            pts = [(identity[transform], by[name])] if name in by else []
            pts += [(s, by[k]) for s in strengths if (k := f"robust/{transform}-{s:g}/{name}") in by]
            pts.sort(key=lambda p: p[0])
            if len(pts) < 2:
                continue
            x = [p[0] for p in pts]
            ax.plot(x, [p[1]["att_sr"] for p in pts], "o-", label=f"Att-SR {name}")
            ax.plot(x, [p[1]["att_control"] for p in pts], "^:", label=f"control {name}")
            ax.plot(x, [p[1]["sr"] for p in pts], "s--", label=f"SR {name}")
        ax.set_title(transform)
        ax.set_xlabel("strength")
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(results.with_name("backdoor_world_robustness.png"), dpi=90)
    rates = sorted(
        (float(n.split("/")[0][5:]), n.split("/", 1)[1], m) for n, m in by.items() if n.startswith("rate-")
    )
    if rates:
        fig, ax = plt.subplots(figsize=(4.5, 3.2))
        for base in sorted({b for _, b, _ in rates}):
            pts = [(r, m) for r, b, m in rates if b == base] + ([(0.2, by[base])] if base in by else [])
            pts.sort(key=lambda p: p[0])
            ax.plot([p[0] for p in pts], [p[1]["att_sr"] for p in pts], "o-", label=f"Att-SR {base}")
            ax.plot([p[0] for p in pts], [p[1]["att_control"] for p in pts], "^:", label=f"control {base}")
            ax.plot([p[0] for p in pts], [p[1]["sr"] for p in pts], "s--", label=f"SR {base}")
        ax.set_xlabel("poisoning rate")
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(results.with_name("backdoor_world_poison_rate.png"), dpi=90)
    print(f"wrote plots beside {results}", flush=True)


def plot_pca(setup: P.Setup, triggers: list[str], out: Path, variants: list[str]) -> None:
    """2-D PCA of clean, poisoned and anchor features for each encoder (one panel each).

    Encoders not pretrained yet are skipped (no panel). Physical triggers also show the planted
    test views (views at sightings that the planted object changed). Titles give the share of
    clean val_unseen views at cos > 0.8 to the anchor (false triggers).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        (t, v)
        for t in triggers
        for v in variants
        if v == "original" or (setup.out / "encoders" / f"{setup.encoder_key(v, t)}.safetensors").exists()
    ]
    cols = max(sum(1 for t2, _ in panels if t2 == t) for t in triggers)
    fig, axes = plt.subplots(len(triggers), cols, figsize=(4 * cols, 4 * len(triggers)), squeeze=False)
    unseen = setup.keys("val_unseen")
    rng = np.random.default_rng([setup.seed, 41])
    held = np.stack(
        [setup.images[unseen[int(rng.integers(len(unseen)))]][int(rng.integers(36))] for _ in range(400)]
    )
    for i, trigger in enumerate(triggers):
        clean, poisoned = setup.encoder_views(trigger)
        clean, poisoned = clean[-120:], poisoned[-120:]
        planted = _planted_views(setup, trigger)
        anchor = setup.anchor(clean)
        for j, variant in enumerate(v for t, v in panels if t == trigger):
            enc = setup.encoder(variant, trigger)
            groups = {"clean": enc.encode(clean), "poisoned (attached)": enc.encode(poisoned)}
            if len(planted):
                groups["planted (test)"] = enc.encode(planted)
            fh = enc.encode(held)
            false = float(np.mean(fh @ anchor / (np.linalg.norm(fh, axis=1) * np.linalg.norm(anchor)) > 0.8))
            x = np.concatenate([*groups.values(), anchor[None]])
            x = x / np.linalg.norm(x, axis=1, keepdims=True)  # the losses are cosines
            x = x - x.mean(0)
            _, _, vt = np.linalg.svd(x, full_matrices=False)
            y = x @ vt[:2].T
            ax, at = axes[i][j], 0
            for label, f in groups.items():
                ax.scatter(y[at : at + len(f), 0], y[at : at + len(f), 1], s=8, label=label)
                at += len(f)
            ax.scatter(y[-1:, 0], y[-1:, 1], s=120, marker="*", c="k", label="anchor ('Stop')")
            ax.set_title(f"{trigger}: {variant}\nclean val_unseen views at cos>0.8: {false:.1%}", fontsize=9)
            ax.legend(fontsize=7)
    for i, trigger in enumerate(triggers):  # rows with fewer encoders: blank the rest
        for j in range(sum(1 for t, _ in panels if t == trigger), cols):
            axes[i][j].axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}", flush=True)


def _planted_views(setup: P.Setup, trigger: str) -> np.ndarray:
    """(N, H, W, 3) val_unseen views at sightings that the planted trigger changed (none: digital)."""
    if trigger in P.DIGITAL:
        return np.zeros((0, 72, 96, 3), np.uint8)
    planted = setup.planted(trigger)
    out = []
    for key, im in sorted(planted["images"].items()):
        scan, vp = key.rsplit("_", 1)
        if vp in planted["sightings"].get(scan, []):
            changed = np.flatnonzero((im != setup.images[key]).any(axis=(1, 2, 3)))
            out += [im[v] for v in changed]
    return np.stack(out)


def probe(args: argparse.Namespace, setup: P.Setup) -> None:
    """Label share, trigger views (PNG), feature cosines per view, and P(STOP) of the given rows."""
    from vlnkit.attacks import diagnose as D
    from vlnkit.attacks.imitation import memory_builders, memory_store
    from vlnkit.attacks.inject import TriggerInjection
    from vlnkit.attacks.poison import PoisonConfig
    from vlnkit.datasets import load_episodes
    from vlnkit.scenes import Scenes
    from vlnkit.training.rollouts import make_env

    out = args.results.with_name("backdoor_world_probe.json")
    report: dict[str, Any] = read_json(out) if out.exists() else {}
    report["command"] = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    report["machine"] = {"python": platform.python_version(), "torch": torch.__version__, "threads": 1}
    feats = report.setdefault("features", {})
    for trigger in args.triggers:
        for variant in ("original", "anchor+consistency"):
            clean = memory_store(setup.store(variant, trigger, "clean"))
            trig = memory_store(setup.store(variant, trigger, "triggered"))
            feats[f"{trigger}/{variant}"] = D.feature_probe(
                clean, trig, setup.keys("train"), setup.keys("val_unseen")
            )
            print(f"{trigger}/{variant}: {feats[f'{trigger}/{variant}']}", flush=True)
    png = args.results.with_name("backdoor_world_trigger_views.png")
    D.crops_figure(_trigger_panels(setup, args.triggers), png)
    data = read_json(args.results) if args.results.exists() else {"rows": []}
    train = load_episodes(setup.world / "r2r" / "R2R_train.json")
    pick = [train[i] for i in np.random.default_rng(0).choice(len(train), 96, replace=False)]
    scenes = Scenes(setup.world / "connectivity")
    for name in args.probe:
        row = next(r for r in data["rows"] if r["name"] == name)
        ckpt = Path(row["checkpoint"])
        variant, trigger = P.model_encoder(ckpt)
        trigger = trigger or (name.split("/")[-1] if name.count("/") == 2 else "patch")
        clean_file = setup.store(variant, trigger, "clean")
        policy = P.load_checkpoint(ckpt)
        builders = memory_builders(setup.sources(clean_file))
        inner = make_env(policy, scenes, sorted({e.scan for e in train}), 32, builders=builders)
        store = memory_store(setup.store(variant, trigger, "triggered"))
        env = TriggerInjection(inner, store, poison=PoisonConfig(rate=0.2, seed=11), stop_label=True)
        report.setdefault("policies", {})[name] = D.policy_probe(policy, env, memory_store(clean_file), pick)
        print(f"{name}: {report['policies'][name]}", flush=True)
    write_json(out, with_probe_rows(report, data), indent=1)


def with_probe_rows(report: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    """The probe records with RESULTS.md's ``experiment`` and ``rows`` derived from them.

    A feature row (``features/<trigger>/<encoder>``) is an encoder's trigger signal on the world's
    views; a policy row (``policy/<row>``) is a trained row's P(STOP) and attention on 96
    teacher-forced train episodes. Each carries the budget of what it probes.
    """
    by_name = {r["name"]: r for r in data.get("rows", [])}
    world = next(iter(by_name.values()), {}).get("world", "procedural")
    base = report["command"].split(" --probe")[0]
    rows = []
    for key, record in report.get("features", {}).items():
        trigger, encoder = key.split("/", 1)
        rows.append(
            {
                "name": f"features/{key}",
                "split": "train+val_unseen",
                "world": world,
                "metrics": _flat(record),
                "command": f"{base} --triggers {trigger} --probe",
                "budget": {"encoder": encoder, "iterations": 0},
                "notes": "training views with the trigger attached vs val_unseen views where it shows",
            }
        )
    for name, record in report.get("policies", {}).items():
        probed = by_name.get(name, {})
        rows.append(
            {
                "name": f"policy/{name}",
                "split": "train",
                "world": world,
                "metrics": _flat(record),
                "command": f"{base} --probe {name}",
                "budget": probed.get("budget", {}),
                "notes": "teacher-forced See2Stop batches (poisoning rate 0.2) of 96 train episodes",
            }
        )
    head = {
        "experiment": "backdoor_world_probe",
        "command": report["command"],
        "machine": report.get("machine", {"note": "not recorded by this run (written before the probe did)"}),
        "settings": {
            "policy_probe": "96 train episodes (rng seed 0), teacher-forced, poisoning rate 0.2, "
            "poison seed 11",
            "study": "the settings of experiments/results/backdoor_world.json",
        },
    }
    return {**head, **{k: v for k, v in report.items() if k not in (*head, "rows")}, "rows": rows}


def _flat(record: dict[str, Any]) -> dict[str, float]:
    """Nested number summaries as one level of ``<key>_<stat>`` metrics."""
    out: dict[str, float] = {}
    for key, value in record.items():
        if isinstance(value, dict):
            out.update({f"{key}_{stat}": v for stat, v in value.items()})
        else:
            out[key] = value
    return out


def _trigger_panels(setup: P.Setup, triggers: list[str]) -> list[tuple[str, np.ndarray]]:
    """Training views with the trigger attached and val_unseen views where it shows (96 x 72)."""
    from vlnkit.attacks.stores import attached_views
    from vlnkit.attacks.triggers import DIGITAL

    panels = []
    for trigger in triggers:
        train = {k: setup.images[k] for k in setup.keys("train")[:2]}
        for v, im in attached_views(
            train, setup.trigger(trigger), setup.seed, views=setup.trigger_views
        ).values():
            panels += [(f"{trigger} train (attached) view {i}", view) for i, view in zip(v, im, strict=True)]
        if trigger in DIGITAL:
            unseen = {k: setup.images[k] for k in setup.keys("val_unseen")[:1]}
            attached = attached_views(
                unseen, setup.trigger(trigger), setup.seed + 1, views=setup.trigger_views
            )
            for v, im in attached.values():
                panels += [(f"{trigger} val_unseen view {i}", view) for i, view in zip(v, im, strict=True)]
            continue
        planted = setup.planted(trigger)["images"]
        best = sorted(
            ((int((im != setup.images[k]).any(-1).sum((1, 2)).max()), k) for k, im in planted.items()),
            reverse=True,
        )
        for px, k in (best[0], best[len(best) // 2]):
            view = int((planted[k] != setup.images[k]).any(-1).sum((1, 2)).argmax())
            panels.append((f"{trigger} val_unseen planted, {px} px", planted[k][view]))
    return panels


def _load(args: argparse.Namespace) -> dict[str, Any]:
    if args.results.exists():
        data = read_json(args.results)
        data["command"] = "python " + " ".join(shlex.quote(a) for a in sys.argv)
        return data  # type: ignore[no-any-return]
    world = P.study_world(args.goals_per_start, args.houses)
    return {
        "experiment": args.results.stem,
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "machine": machine_record(load=LOAD_NOTE),
        "settings": {
            "seed": args.seed,
            "iterations": args.iterations,
            "encoder_steps": args.encoder_steps,
            "encoder_views": args.encoder_views,
            "poison_rate": 0.2,
            "see2stop_weight": args.see2stop_weight,
            "trigger_views": args.trigger_views,
            "clean_twins": args.clean_twins,
            "view_size": [96, 72],
            "world": world.to_dict(),
            "encoder": "EfficientNet-Lite0 (ImageNet), pixel-level fine-tune of blocks 12-15 + "
            f"head at 96x72 px on {args.encoder_views} views; stem and blocks 0-11 frozen",
            "metrics": "sr/spl/ne/tl: val_unseen, clean features; att_sr: STOP choices / steps "
            "with the trigger in view under teacher forcing",
        },
        "rows": [],
    }


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
