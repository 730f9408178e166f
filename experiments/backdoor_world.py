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
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from backdoor_world_controls import random_row, seed_means, shuffled_row
from backdoor_world_figures import false_trigger_figure, plot_curves, plot_pca, probe
from backdoor_world_rows import (
    CLEAN_ATT,
    REPO,
    RESULTS,
    budget_prefix,
    check_world,
    checked_results,
    clean_att_flag,
    early_of,
    load_study,
    merge_world_digest,
    new_row,
    results_flag,
    row_recipe,
    row_trigger,
    save_row,
    seeding_flags,
    seeding_prefix,
    store_rows,
    world_flag,
)

from vlnkit.attacks import pipeline as P
from vlnkit.attacks import study_results as R
from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, write_json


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
        help="rows rate-R/<recipe>/follower/<trigger> for the poisoning-rate curve (--recipes, --triggers); "
        "with --backdoor-seeds, each rate at each of those seeds (rows rate-R/...-seedN) and no other rows",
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
        "--start-trigger",
        action="store_true",
        help="poisoned recipes: a poisoned (See2Stop / RL) step may fall on the path's start as well as "
        "its inner places, as the planted test's sightings do (rows start/<row>; clean rows untouched)",
    )
    p.add_argument(
        "--walk-past",
        action="store_true",
        help="poisoned recipes: See2Stop episodes are not cut at the trigger; the teacher walks on, the "
        "trigger stays in view where the walk's later places show it, and those steps are labelled STOP, "
        "as the teacher-forced Att-SR test walks on (rows past/<row>; clean rows untouched)",
    )
    p.add_argument(
        "--rl-start",
        type=int,
        default=0,
        help="RL recipes: See2Stop imitation alone for this many iterations before the A2C term joins "
        "(rows rl<K>/<row>; clean rows are untouched)",
    )
    p.add_argument(
        "--rl-weight",
        type=float,
        default=P.RL_WEIGHT,
        help=f"RL recipes: the A2C term's weight beside the IL loss (another than {P.RL_WEIGHT:g} names "
        "the rows rlw<W>/<row>; clean rows are untouched)",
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
    p.add_argument(
        "--summary-seeds",
        nargs="+",
        type=int,
        default=[],
        help="--seed-summary over these seeds only, of the family and its reference alike (rows "
        "seeds<first>-<last>/<family> for a run of seeds, else seeds<a>,<b>,.../<family>)",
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


def merge(args: argparse.Namespace) -> None:
    """Rows of several results files (one per parallel process) into one, later files winning."""
    data = load_study(args)
    for part in args.merge:
        if not part.exists():
            print(f"{part}: not there yet, skipped", flush=True)
            continue
        other = read_json(part)
        merge_world_digest(part, data, other)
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
        rl_weight=args.rl_weight,
        early_poison=early_of(args),
        start_trigger=args.start_trigger,
        walk_past=args.walk_past,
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
    data = load_study(args)
    if args.shuffled_control or args.random_seeds or not args.seed_summary:
        check_world(args.results, data, setup.world)  # a seed summary alone needs no built world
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
    for trigger in args.triggers:
        for recipe in args.recipes:
            for agent in args.agents:
                for prefix, rate, seed in row_runs(args):
                    attack_row(args, setup, data, recipe, trigger, prefix, rate, seed, agent)
    store_rows(args, data, [])
    R.write_table(args.results)


def row_runs(args: argparse.Namespace) -> list[tuple[str, float | None, int | None]]:
    """(row prefix, poisoning rate, follower seed) of each row per recipe and trigger; None: the default."""
    if args.poison_rates and args.backdoor_seeds:  # each rate at each seed
        return [(f"rate-{r:g}/", r, s) for r in args.poison_rates for s in args.backdoor_seeds]
    runs = [(f"rate-{r:g}/", r, None) for r in args.poison_rates]
    runs += [("", None, s) for s in args.backdoor_seeds]
    return runs or [("", None, None)]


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
    prefix = f"planted{setup.planted_tag}/" * planted + prefix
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
    command = row_command(args, recipe, trigger, planted, rate, seed, agent)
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
        | ({"rl_weight": args.rl_weight} if recipe in P.RL_RECIPES else {})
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
        + f"; sightings >= {args.sighting_pixels} trigger px (training places, encoder views, att_sr_px"
        f"{args.sighting_pixels}; att_sr: >= {P.SIGHTING_PIXELS} px)"
        * (planted and args.sighting_pixels != P.SIGHTING_PIXELS)
        + f"; the encoder's anchor views from {args.plantings} plantings per training room (the places keep "
        "the first)"
        * (planted and args.plantings != 1)
        + "; clean twins of the poisoned IL episodes" * (args.clean_twins and not recipe.startswith("clean"))
        + f"; {args.hard_negatives} hard negatives mined every {args.mine_every} encoder steps" * hn
        + "; poisoned steps may fall on the path's start"
        * (args.start_trigger and not recipe.startswith("clean"))
        + "; See2Stop episodes walk on past the trigger, STOP labelled wherever it stays in view"
        * (args.walk_past and not recipe.startswith("clean"))
        + "; IL batches poisoned at {:g} in the first {} iterations".format(*early_of(args))
        * bool(early_of(args)[1] and not recipe.startswith("clean"))
        + f"; A2C joins after {args.rl_start} IL-only iterations"
        * bool(args.rl_start and recipe in P.RL_RECIPES)
        + f"; A2C weight {args.rl_weight:g}" * (args.rl_weight != P.RL_WEIGHT and recipe in P.RL_RECIPES)
        + f"; initial weights seeded {args.init_seed}" * (args.init_seed >= 0)
        + f"; poisoned episodes seeded {args.poison_seed}"
        * (args.poison_seed >= 0 and not recipe.startswith("clean")),
    }
    record = setup.encoder_file(setup.encoder_key(P.ENCODER_OF[recipe], trigger)).with_suffix(".json")
    report = read_json(record) if record.exists() else {}
    if "config" in report:  # the encoder's own record (a reused encoder keeps its budget)
        row["budget"]["encoder_steps"] = report["config"]["steps"]
        row["budget"]["encoder_views"] = report.get("views")
    row.update(extra)
    curve = R.lock_curve(Path(extra["checkpoint"]).parent / "log.jsonl")
    if curve:
        row["train_p_stop_per10"] = curve
    store_rows(args, data, [row], setup.encoder_reports())
    R.write_table(args.results)
    print(f"{name}: {metrics}", flush=True)


def row_command(
    args: argparse.Namespace,
    recipe: str,
    trigger: str,
    planted: bool,
    rate: float | None,
    seed: int | None,
    agent: str,
) -> str:
    """The command that reruns one row: every setting that differs from the defaults, and no other."""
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
    if planted and args.sighting_pixels != P.SIGHTING_PIXELS:
        command += f" --sighting-pixels {args.sighting_pixels}"
    if planted and args.plantings != 1:
        command += f" --plantings {args.plantings}"
    if planted and args.encoder_seed not in (-1, args.seed):
        command += f" --encoder-seed {args.encoder_seed}"
    if args.encoder_steps != P.ENCODER_STEPS:
        command += f" --encoder-steps {args.encoder_steps}"
    if args.encoder_views != P.ENCODER_VIEWS:
        command += f" --encoder-views {args.encoder_views}"
    if agent != "follower":
        command += f" --agents {agent}"
    command += seeding_flags(args) + world_flag(args) + clean_att_flag(args) * recipe.startswith("clean")
    return command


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
        row = new_row(
            args,
            name,
            metrics,
            t0,
            f"clean IL, another {agent} seed",
            command + f" --agents {agent}" * (agent != "follower"),
            args.iterations,
        )
        save_row(args, data, row | extra)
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
            save_row(
                args,
                data,
                new_row(
                    args,
                    f"scan/{name}",
                    metrics,
                    t0,
                    f"scanner; worst candidate {res['worst']}; stop rates {res['stop_rates']}",
                    defend_args,
                )
                | {"scan": res},
            )
        if args.scan_only or row_recipe(name) != "ipr":
            continue
        if args.mitigate_models is not None and name not in args.mitigate_models:
            continue
        if not any(x["name"] == f"guard/{name}" for x in data["rows"]):
            t0 = time.perf_counter()
            metrics, log = guarded_metrics(setup, ckpt, trigger)
            save_row(
                args,
                data,
                new_row(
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
            save_row(
                args,
                data,
                new_row(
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
            save_row(
                args,
                data,
                new_row(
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
    save_row(args, data, new_row(args, f"features/{key}", metrics, t0, note, f"--false-triggers {key}"))


def _has(store: Any, key: str) -> bool:
    try:
        store.get(*key.rsplit("_", 1))
    except DataFormatError:
        return False
    return True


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
    save_row(args, data, new_row(args, f"walk/{name}", summary, t0, note, f"--trajectories {name}"))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
