"""CMA vs seq2seq paired by training seed, per budget, from ``intuit_world.py``'s results file.

No training. For each budget (TF@150 is the plain row, TF@N the ``@N`` row), the per-seed
difference CMA - seq2seq in SR (and sr_stop, SPL) points, its mean and paired SE (sd of the
per-seed differences / sqrt(n)), and the "clear margin" rule committed before the K = 3 rows
existed (issue 11's status file, commit 1d01db7): mean >= 5 points, > 2 paired SE, positive on
every seed. With ``--runs`` (the rows' run folders, holding ``val_unseen_outcomes.json``) also
the goals each model reaches beyond the first at a start pose: on a world with K goals per start
a policy that ignores the instruction reaches at most one, so these need the words.

    python experiments/intuit_paired.py --budgets 150 300 450 --runs runs/issue11/intuitk3/runs
"""

from __future__ import annotations

import argparse
import math
import statistics as st
from collections import defaultdict
from pathlib import Path
from typing import Any

from intuit_world import run_folder_name

from vlnkit.io import read_json

REPO = Path(__file__).resolve().parents[1]
CMA, SEQ = "cma/law/tf/i1", "seq2seq"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=REPO / "experiments" / "results" / "intuit_world_k3.json")
    p.add_argument("--world", default="procedural-80-seed1-short-k3", help="the rows' world")
    p.add_argument("--budgets", type=int, nargs="+", default=[150, 300, 450])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--runs", type=Path, help="run folders with val_unseen_outcomes.json (goals per pose)")
    return p.parse_args(argv)


def row_key(name: str, budget: int) -> str:
    return name if budget == 150 else f"{name}@{budget}"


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
        pose = (
            e["scan"],
            tuple(round(x, 3) for x in e["start_position"]),
            tuple(round(x, 4) for x in e["start_rotation"]),
        )
        if e["sr"]:
            reached[pose].add(tuple(round(x, 3) for x in e["goal_position"]))
    return sum(max(0, len(goals) - 1) for goals in reached.values())


def run_folder(name: str, budget: int, seed: int) -> str:
    return run_folder_name(row_key(name, budget) + (f"/seed{seed}" if seed else ""))


def line(label: str, diffs: list[float]) -> str:
    mean, se = paired(diffs)
    return f"{label:34s} {mean:+6.1f} (SE {se:.1f})  per seed " + ", ".join(f"{d:+.1f}" for d in diffs)


def main() -> None:
    args = parse_args()
    rows = seed_rows(args.results, args.world)
    seeds = [
        s
        for s in args.seeds
        if all(s in rows.get(row_key(n, b), {}) for n in (CMA, SEQ) for b in args.budgets)
    ]
    print(f"seeds with every row: {seeds}")
    for metric in ("sr", "sr_stop", "spl"):
        print(f"== CMA - seq2seq, {metric} points")
        for b in args.budgets:
            diffs = [
                100 * (rows[row_key(CMA, b)][s][metric] - rows[row_key(SEQ, b)][s][metric]) for s in seeds
            ]
            print(line(f"TF@{b}", diffs) + (f"\n    rule: {clear_margin(diffs)}" if metric == "sr" else ""))
    if args.runs is None:
        return
    print("== goals beyond the first per start pose (needs the words)")
    for b in args.budgets:
        files = {
            n: [args.runs / run_folder(n, b, s) / "val_unseen_outcomes.json" for s in seeds]
            for n in (CMA, SEQ)
        }
        if not all(f.is_file() for fs in files.values() for f in fs):
            print(f"TF@{b}: not every run folder has val_unseen_outcomes.json (older rows)")
            continue
        counts = {n: [extra_goals(read_json(f)["episodes"]) for f in fs] for n, fs in files.items()}
        print(f"TF@{b}: CMA {counts[CMA]}, seq2seq {counts[SEQ]}")
        print(line("  CMA - seq2seq", [float(c - q) for c, q in zip(counts[CMA], counts[SEQ], strict=True)]))


if __name__ == "__main__":
    main()
