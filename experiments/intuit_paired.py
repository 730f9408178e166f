"""Two rows paired by training seed, per budget, from ``intuit_world.py``'s results file.

No training. For each pair A B (default CMA and seq2seq; ``--pair`` again for more) and each
budget (TF@150 is the plain row, TF@N the ``@N`` row): the per-seed difference A - B in SR (and
sr_stop, SPL) points, its mean and paired SE (sd of the per-seed differences / sqrt(n)), the
"clear margin" rule committed before the K = 3 rows existed (issue 11's status file, commit
1d01db7: mean >= 5 points, > 2 paired SE, positive on every seed), and the same rule for B over A.
With ``--runs`` (the rows' run folders, holding ``val_unseen_outcomes.json``) also the goals each
row reaches beyond the first at a start pose: on a world with K goals per start a policy that
ignores the instruction reaches at most one, so these need the words; and the wrong-goal rate
(``goal_choice``: episodes that end within 3 m of another goal of their start pose), against SR.

    python experiments/intuit_paired.py --budgets 150 300 450 --runs runs/issue11/intuitk3/runs
    python experiments/intuit_paired.py --results experiments/results/intuit_world_k3h160_s18.json \
        --world procedural-160-seed1-short-k3 --budgets 600 --plain-budget 600 \
        --runs runs/issue11/intuit160k3/runs
    python experiments/intuit_paired.py --results experiments/results/intuit_world_k3_s15.json --seeds 0 1 2 \
        --budgets 150 300 --pair cma/law/tf/i15/decay cma/law/tf/i1 \
        --pair cma/law/tf/i15/uniform cma/law/tf/i1
"""

from __future__ import annotations

import argparse
import math
import statistics as st
from collections import defaultdict
from pathlib import Path
from typing import Any

from intuit_world import OUTCOMES, run_folder_name

from vlnkit.io import read_json

REPO = Path(__file__).resolve().parents[1]
CMA, SEQ = "cma/law/tf/i1", "seq2seq"
PLAIN_BUDGET = 150  # updates of the grid's rows without @N


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=REPO / "experiments" / "results" / "intuit_world_k3.json")
    p.add_argument("--world", default="procedural-80-seed1-short-k3", help="the rows' world")
    p.add_argument("--budgets", type=int, nargs="+", default=[150, 300, 450])
    p.add_argument("--plain-budget", type=int, default=PLAIN_BUDGET,
                   help="updates of the rows without @N (150 for the grid; 600 for the 160-house rows)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--runs", type=Path, help="run folders with val_unseen_outcomes.json (goals per pose)")
    p.add_argument("--pair", nargs=2, action="append", metavar=("A", "B"),
                   help=f"rows compared as A - B (repeatable; default {CMA} {SEQ})")
    args = p.parse_args(argv)
    args.pair = [tuple(x) for x in args.pair or [(CMA, SEQ)]]
    return args


def row_key(name: str, budget: int, plain: int = 150) -> str:
    """The row of ``name`` at ``budget`` updates: the plain row at ``plain``, else ``name@budget``."""
    return name if budget == plain else f"{name}@{budget}"


def seed_rows(results: Path, world: str) -> dict[str, dict[int, dict[str, float]]]:
    """Row name without its ``/seedN`` -> seed -> metrics (seed 0 has no suffix)."""
    out: dict[str, dict[int, dict[str, float]]] = defaultdict(dict)
    for r in read_json(results)["rows"]:
        if r["world"] != world:
            continue
        base, _, seed = r["name"].rpartition("/seed")
        if base and seed.isdigit():
            out[base][int(seed)] = r["metrics"]
        else:
            out[r["name"]][0] = r["metrics"]
    return out


def paired(values: list[float]) -> tuple[float, float]:
    """Mean and paired SE (nan with one seed)."""
    se = st.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else math.nan
    return st.fmean(values), se


def clear_margin(diffs: list[float]) -> dict[str, bool]:
    mean, se = paired(diffs)
    return {"mean >= 5": mean >= 5, "> 2 SE": mean > 2 * se, "positive on every seed": min(diffs) > 0}


def extra_goals(episodes: list[dict[str, Any]]) -> int:
    """Goals reached beyond the first per start pose, summed over the poses."""
    reached: dict[tuple[Any, ...], set[tuple[float, ...]]] = defaultdict(set)
    for e in episodes:
        if e["sr"]:
            reached[_pose(e)].add(_goal(e))
    return sum(max(0, len(goals) - 1) for goals in reached.values())


WRONG_GOAL_RADIUS = 3.0  # m, the success radius, measured in a straight line to the other goals


def goal_choice(episodes: list[dict[str, Any]]) -> tuple[float, float]:
    """(SR, wrong-goal rate): the share of episodes that end, unsuccessfully, within 3 m (straight line)
    of another goal of their start pose. A policy blind to the instruction that reaches one of a pose's
    K goals has K - 1 wrong ends per right one; one that reads it perfectly has none."""
    goals: dict[tuple[Any, ...], set[tuple[float, ...]]] = defaultdict(set)
    for e in episodes:
        goals[_pose(e)].add(_goal(e))
    wrong = 0
    for e in episodes:
        others = (g for g in goals[_pose(e)] if g != _goal(e))
        wrong += not e["sr"] and any(math.dist(e["end_position"], g) <= WRONG_GOAL_RADIUS for g in others)
    return sum(e["sr"] for e in episodes) / len(episodes), wrong / len(episodes)


def _goal(e: dict[str, Any]) -> tuple[float, ...]:
    return tuple(round(x, 3) for x in e["goal_position"])


def _pose(e: dict[str, Any]) -> tuple[Any, ...]:
    return (
        e["scan"],
        tuple(round(x, 3) for x in e["start_position"]),
        tuple(round(x, 4) for x in e["start_rotation"]),
    )


def run_folder(name: str, budget: int, seed: int, plain: int = 150) -> str:
    return run_folder_name(row_key(name, budget, plain) + (f"/seed{seed}" if seed else ""))


def line(label: str, diffs: list[float]) -> str:
    mean, se = paired(diffs)
    return f"{label:34s} {mean:+6.1f} (SE {se:.1f})  per seed " + ", ".join(f"{d:+.1f}" for d in diffs)


def main() -> None:
    args = parse_args()
    rows = seed_rows(args.results, args.world)
    for a, b in args.pair:
        compare(args, rows, a, b)


def compare(args: argparse.Namespace, rows: dict[str, dict[int, dict[str, float]]], a: str, b: str) -> None:
    """Print A - B per budget (SR, sr_stop, SPL; both rules on SR) and, with --runs, goals per pose."""
    keys = [row_key(n, k, args.plain_budget) for n in (a, b) for k in args.budgets]
    seeds = [s for s in args.seeds if all(s in rows.get(key, {}) for key in keys)]
    print(f"#### {a} - {b}; seeds with every row: {seeds}")
    for metric in ("sr", "sr_stop", "spl"):
        print(f"== {a} - {b}, {metric} points")
        for k in args.budgets:
            key_a, key_b = row_key(a, k, args.plain_budget), row_key(b, k, args.plain_budget)
            diffs = [100 * (rows[key_a][s][metric] - rows[key_b][s][metric]) for s in seeds]
            rules = (f"\n    rule, A over B: {clear_margin(diffs)}"
                     f"\n    rule, B over A: {clear_margin([-d for d in diffs])}")
            print(line(f"TF@{k}", diffs) + (rules if metric == "sr" else ""))
    if args.runs is None:
        return
    print("== goals beyond the first per start pose (needs the words)")
    for k in args.budgets:
        folders = {n: [run_folder(n, k, s, args.plain_budget) for s in seeds] for n in (a, b)}
        files = {n: [args.runs / f / OUTCOMES for f in fs] for n, fs in folders.items()}
        if not all(f.is_file() for fs in files.values() for f in fs):
            print(f"TF@{k}: not every run folder has val_unseen_outcomes.json (older rows)")
            continue
        episodes = {n: [read_json(f)["episodes"] for f in fs] for n, fs in files.items()}
        counts = {n: [extra_goals(e) for e in eps] for n, eps in episodes.items()}
        print(f"TF@{k}: {a} {counts[a]}, {b} {counts[b]}")
        print(line(f"  {a} - {b}", [float(c - q) for c, q in zip(counts[a], counts[b], strict=True)]))
        for n, eps in episodes.items():
            sr, wrong = (st.mean(x) for x in zip(*(goal_choice(e) for e in eps), strict=True))
            ratio = f"{wrong / sr:.2f}" if sr else "-"
            print(f"  {n}: SR {sr:.3f}, ends near another goal {wrong:.3f} (wrong / right {ratio})")


if __name__ == "__main__":
    main()
