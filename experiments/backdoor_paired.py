"""Paired seeds of backdoor_world.py rows: each row against its twin without a name part, and the clean row.

A lever names its rows with a part such as ``start/past/``; its twin is the same name with ``--twin``
(default: nothing) in its place, trained on the same seed, found in any of ``--sources`` or ``--rows``;
rows without a twin are left out. Per seed it prints the lever's metrics, the
twin's and the differences, then each difference's mean and SE over the seeds (sample sd / sqrt n),
and the SR against the same seed's clean row (``<world>/it<N>/clean-seed<S>/follower``).
No training. Reproduce the session-19 table:

    python experiments/backdoor_paired.py --rows experiments/results/backdoor_world_h40k3_s19.json \\
        --part start/past/ --match px300-x3 --sources experiments/results/backdoor_world_h40k3_s1[4-8].json
    python experiments/backdoor_paired.py --rows experiments/results/backdoor_world_h40k3_s19.json \
        --part start/past/ --twin start/   # walk-past against the start-only rows of the same seeds
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vlnkit.attacks.study_results import mean_sd_se, row_head, seed_of
from vlnkit.io import read_json

METRICS = ("att_sr", "att_sr_px300", "sr")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--rows", type=Path, required=True, help="results file holding the lever's rows")
    p.add_argument("--part", required=True, help="the name part the lever adds, e.g. start/past/")
    p.add_argument("--twin", default="", help="what stands in the twin's name for --part (default: nothing)")
    p.add_argument("--match", default="", help="only rows whose name contains this (e.g. a trigger)")
    p.add_argument("--sources", type=Path, nargs="+", default=[], help="results files holding the twins")
    p.add_argument("--metrics", nargs="+", default=list(METRICS))
    return p.parse_args(argv)


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and its SE (sample sd / sqrt n; nan for one value)."""
    mean, _, se = mean_sd_se(values)
    return mean, se


def clean_name(name: str, seed: int) -> str:
    """The clean row of a poisoned row's world and budget: ``h40k3/it1000/clean-seed<S>/follower``."""
    return f"{row_head(name)}clean-seed{seed}/follower"


def pairs(
    rows: list[dict[str, Any]], part: str, twin: str, match: str, known: dict[str, dict[str, Any]]
) -> list[tuple[dict[str, Any], dict[str, Any], dict[str, Any] | None]]:
    """(lever row, its twin, the seed's clean row or None) for each lever row that has a twin."""
    out = []
    for row in rows:
        name = row["name"]
        pair = known.get(name.replace(part, twin, 1))
        if part in name and match in name and pair is not None:
            out.append((row, pair, known.get(clean_name(name, seed_of(name)))))
    return out


def table(found: list[tuple[dict, dict, dict | None]], metrics: Sequence[str]) -> list[str]:
    """Markdown lines: per seed lever / twin / difference, then the mean difference (SE)."""
    head = " | ".join(f"{m}: lever / twin / diff" for m in metrics)
    lines = [f"| row | {head} | sr - clean |", "|---|" + "---|" * (len(metrics) + 1)]
    diffs: dict[str, list[float]] = {m: [] for m in metrics}
    gaps: list[float] = []
    for row, twin, clean in found:
        cells = []
        for m in metrics:
            a, b = row["metrics"].get(m), twin["metrics"].get(m)
            if a is None or b is None:
                cells.append(f"{a} / {b} / -")
                continue
            diffs[m].append(a - b)
            cells.append(f"{a:.4f} / {b:.4f} / {a - b:+.4f}")
        gap = None if clean is None else 100 * (row["metrics"]["sr"] - clean["metrics"]["sr"])
        if gap is not None:
            gaps.append(gap)
        lines.append(
            f"| {row['name']} | " + " | ".join(cells) + f" | {'-' if gap is None else f'{gap:+.2f}'} |"
        )
    summary = []
    for m in metrics:
        if diffs[m]:
            mean, se = mean_se(diffs[m])
            summary.append(f"{mean:+.4f} (SE {se:.4f}, n {len(diffs[m])})")
        else:
            summary.append("-")
    gap_cell = "-" if not gaps else "{:+.2f} (SE {:.2f}, n {})".format(*mean_se(gaps), len(gaps))
    lines.append("| mean difference | " + " | ".join(summary) + f" | {gap_cell} |")
    return lines


def main() -> None:
    args = parse_args()
    rows = read_json(args.rows)["rows"]
    known = {r["name"]: r for f in [*args.sources, args.rows] for r in read_json(f)["rows"]}
    print("\n".join(table(pairs(rows, args.part, args.twin, args.match, known), args.metrics)))


if __name__ == "__main__":
    main()
