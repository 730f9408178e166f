"""Results rows of ``experiments/backdoor_world.py``: the results file a run writes to, the row record
and its rerun command (the flags that name a row's world, budget and seeding), and a row's study
setup read back from its command. Split from the script so that the script and its siblings
(``backdoor_world_controls``, ``backdoor_world_figures``) build rows one way."""

from __future__ import annotations

import argparse
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from results_rows import LOAD_NOTE, machine_record

from vlnkit.attacks import pipeline as P
from vlnkit.io import exclusive_lock, read_json, write_json

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "experiments" / "results" / "backdoor_world.json"
CLEAN_ATT = ["patch", "sig"]  # the triggers a clean row's Att-SR is measured for by default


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


def load_study(args: argparse.Namespace) -> dict[str, Any]:
    if args.results.exists():
        data = read_json(args.results)
        data["command"] = "python " + " ".join(shlex.quote(a) for a in sys.argv)
        return data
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


def check_world(results: Path, data: dict[str, Any], world: Path) -> None:
    """Record the built world's digest in the results' settings (``world_digest``), or stop if the file's rows
    were trained on another build of the world (one rebuilt differently, on another machine)."""
    digest = P.world_digest(world)
    recorded = data.setdefault("settings", {}).setdefault("world_digest", digest)
    if recorded != digest:
        raise SystemExit(
            f"{results}: settings.world_digest: its rows were trained on a world of digest {recorded}, but "
            f"{world} has digest {digest}; use another --results for rows of this build"
        )


def merge_world_digest(part: Path, data: dict[str, Any], other: dict[str, Any]) -> None:
    """Carry a part file's ``world_digest`` into the merged file; stop if the two were built apart."""
    theirs = other.get("settings", {}).get("world_digest")
    if theirs is None:
        return
    ours = data.setdefault("settings", {}).setdefault("world_digest", theirs)
    if ours != theirs:
        raise SystemExit(
            f"{part}: settings.world_digest: its rows were trained on a world of digest {theirs}, the merged "
            f"file's on {ours}; a part from another build of the world cannot be merged into it"
        )


def early_of(args: argparse.Namespace) -> tuple[float, int]:
    """(IL poisoning rate, iterations) of ``--early-poison``; (0.0, 0) when off."""
    rate, iterations = args.early_poison
    if float(iterations) != int(iterations):
        raise SystemExit(f"--early-poison: ITERATIONS must be a whole number, got {iterations}")
    return float(rate), int(iterations)


def seeding_prefix(args: argparse.Namespace, recipe: str) -> str:
    """``early-r<R>x<K>/``, ``start/``, ``past/``, ``rl<K>/``, ``rlw<W>/``, ``init<N>/``, ``poison<N>/`` for
    rows trained with those settings (run_dir_of's order)."""
    rate, until = early_of(args)
    prefix = f"early-r{rate:g}x{until}/" if until and not recipe.startswith("clean") else ""
    prefix += "start/" if args.start_trigger and not recipe.startswith("clean") else ""
    prefix += "past/" if args.walk_past and not recipe.startswith("clean") else ""
    prefix += f"rl{args.rl_start}/" if args.rl_start and recipe in P.RL_RECIPES else ""
    prefix += f"rlw{args.rl_weight:g}/" if args.rl_weight != P.RL_WEIGHT and recipe in P.RL_RECIPES else ""
    prefix += f"init{args.init_seed}/" if args.init_seed >= 0 else ""
    return prefix + (
        f"poison{args.poison_seed}/" if args.poison_seed >= 0 and not recipe.startswith("clean") else ""
    )


def seeding_flags(args: argparse.Namespace) -> str:
    """The command-line flags of :func:`seeding_prefix`'s settings."""
    rate, until = early_of(args)
    flags = f" --early-poison {rate:g} {until}" if until else ""
    flags += " --start-trigger" if args.start_trigger else ""
    flags += " --walk-past" if args.walk_past else ""
    flags += f" --rl-start {args.rl_start}" if args.rl_start else ""
    flags += f" --rl-weight {args.rl_weight:g}" if args.rl_weight != P.RL_WEIGHT else ""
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


def results_flag(args: argparse.Namespace) -> str:
    """`` --results FILE`` for a row written to another results file than the default (else '')."""
    # a merge's Namespace may lack them
    default = default_results(getattr(args, "goals_per_start", 1), getattr(args, "houses", None))
    return "" if args.results.resolve() == default.resolve() else f" --results {args.results}"


def new_row(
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


def save_row(args: argparse.Namespace, data: dict[str, Any], row: dict[str, Any]) -> None:
    store_rows(args, data, [row])
    print(f"{row['name']}: {row['metrics']}", flush=True)


def store_rows(
    args: argparse.Namespace,
    data: dict[str, Any],
    rows: list[dict[str, Any]],
    encoders: dict[str, Any] | None = None,
) -> None:
    """Write ``rows`` (and ``encoders`` records) into the results file as it is on disk now, under its
    lock, then make ``data`` that file: rows that other processes wrote since this one read the file
    are kept. The file's settings win; keys only ``data`` has (a world digest just recorded) are added."""
    with exclusive_lock(args.results):
        fresh = read_json(args.results) if args.results.exists() else dict(data)
        names = {r["name"] for r in rows}
        fresh["rows"] = [r for r in fresh.get("rows", []) if r["name"] not in names] + rows
        if "command" in data:  # this invocation's command line (load_study records it)
            fresh["command"] = data["command"]
        fresh["settings"] = data.get("settings", {}) | fresh.get("settings", {})
        if encoders:
            fresh["encoders"] = fresh.get("encoders", {}) | encoders
        write_json(args.results, fresh, indent=1)
    data.clear()
    data.update(fresh)


def row_trigger(name: str) -> str:
    """The trigger of a row ``[prefix/]<recipe>/<agent>/<trigger>[-seedN]``; clean rows: ``patch``."""
    parts = name.split("/")
    if parts[-2:-1] != ["follower"] and parts[-2:-1] != ["transformer"]:
        return "patch"
    return parts[-1].split("-seed")[0]


def row_recipe(name: str) -> str:
    """The recipe of a poisoned row ``[prefix/...]<recipe>/<agent>/<trigger>[-seedN]`` (any prefix depth);
    "" for a row of another shape (clean rows, ``<recipe>/<agent>[-seedN]``)."""
    parts = name.split("/")
    return parts[-3] if len(parts) >= 3 and parts[-2] in ("follower", "transformer") else ""


def row_study(row: dict[str, Any], out: Path) -> P.Setup:
    """The :class:`Setup` of a trained row's command (its study flags: trigger views, world, seed)."""
    p = argparse.ArgumentParser(add_help=False)
    P.add_study_arguments(p)
    flags, _ = p.parse_known_args(shlex.split(row["command"])[2:])
    return P.Setup(out, **P.study_kwargs(flags))
