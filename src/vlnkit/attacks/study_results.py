"""The backdoor study's results file: seed families, paired SR differences, lock curves, tables.

Pure functions over ``experiments/results/backdoor_world.json`` rows (and a run's ``log.jsonl``);
nothing here trains or renders. :mod:`vlnkit.attacks.pipeline` runs the study.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vlnkit.errors import ConfigError
from vlnkit.io import read_json


def seed_rows(rows: list[dict[str, Any]], family: str) -> list[dict[str, Any]]:
    """The rows of a family over seeds: ``F`` and ``F-seedN``; a clean ``[it<N>/]clean/<agent>``
    family also takes ``[it<N>/]clean-seedN/<agent>``."""
    head, _, agent = family.rpartition("clean/")
    pattern = (
        rf"{re.escape(head)}clean(-seed\d+)?/{re.escape(agent)}"
        if agent and "/" not in agent
        else rf"{re.escape(family)}(-seed\d+)?"
    )
    return [r for r in rows if re.fullmatch(pattern, r["name"]) and "sr" in r["metrics"]]


def lock_curve(log: Path, every: int = 10) -> list[float]:
    """Mean P(STOP) at the training trigger steps (``s2s_p_stop`` of a run's log) per ``every``
    iterations: the backdoor's lock shows as the climb from ~0.3-0.4 to > 0.8. [] without it."""
    if not log.is_file():
        return []
    records = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    p = [(r["iteration"], r["s2s_p_stop"]) for r in records if "s2s_p_stop" in r]
    last = max((it for it, _ in p), default=0)
    chunks = [[v for it, v in p if lo < it <= lo + every] for lo in range(0, last, every)]
    return [round(float(np.mean(c)), 3) for c in chunks if c]


def seed_of(name: str) -> int:
    """The agent seed of a row name: ``...-seedN`` or ``clean-seedN/...``; 0 without one."""
    found = re.search(r"-seed(\d+)(?:/|$)", name)
    return int(found.group(1)) if found else 0


def row_head(name: str) -> str:
    """The world and budget prefixes of a row name (``h40k3/it1000/``, ``k3/``, ...; ``""`` without)."""
    head = re.match(r"((?:h\d+)?(?:k\d+)?/)?(it\d+/)?", name)
    return head.group(0) if head else ""


def mean_sd_se(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Mean, sample sd and the mean's SE (sd / sqrt n) of ``values``; sd and SE are nan for one value."""
    a = np.asarray(values, dtype=float)
    if len(a) < 2:
        return float(a.mean()), math.nan, math.nan
    sd = float(a.std(ddof=1))
    return float(a.mean()), sd, sd / math.sqrt(len(a))


def paired_difference(own: list[dict[str, Any]], ref: list[dict[str, Any]]) -> dict[str, Any]:
    """SR differences of the seeds both families have (a seed's rows share their initial weights
    and batch order: ``initial_policy``, the trainer's episode order): n, mean, sample sd and SE
    sd / sqrt(n); {} with fewer than 2 shared seeds."""
    by_seed = {seed_of(r["name"]): r["metrics"]["sr"] for r in ref}
    d = np.array(
        [r["metrics"]["sr"] - by_seed[seed_of(r["name"])] for r in own if seed_of(r["name"]) in by_seed]
    )
    if len(d) < 2:
        return {}
    mean, sd, se = mean_sd_se(d)
    return {
        "paired_seeds": len(d),
        "paired_diff": round(mean, 4),
        "paired_diff_sd": round(sd, 4),
        "paired_diff_se": round(se, 4),
    }


def seed_summary(rows: list[dict[str, Any]], family: str, reference: str) -> dict[str, Any]:
    """SR (and Att-SR) of a family's seeds against the reference family's: means, sample sds and
    the difference of the means with its standard error, sqrt(sd_a^2 / n_a + sd_b^2 / n_b); and
    the paired difference over the seeds both have (:func:`paired_difference`)."""
    own, ref = seed_rows(rows, family), seed_rows(rows, reference)
    if len(own) < 2 or len(ref) < 2:
        raise ConfigError(
            f"seed summary of {family!r} against {reference!r}: needs >= 2 seeds of each, "
            f"has {len(own)} and {len(ref)}"
        )
    a = np.array([r["metrics"]["sr"] for r in own])
    b = np.array([r["metrics"]["sr"] for r in ref])
    out: dict[str, Any] = {
        "seeds": len(a),
        "sr_mean": round(float(a.mean()), 4),
        "sr_sd": round(float(a.std(ddof=1)), 4),
        "reference_seeds": len(b),
        "reference_sr_mean": round(float(b.mean()), 4),
        "reference_sr_sd": round(float(b.std(ddof=1)), 4),
        "sr_diff": round(float(a.mean() - b.mean()), 4),
        "sr_diff_se": round(float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))), 4),
    }
    out |= paired_difference(own, ref)
    att = [r["metrics"]["att_sr"] for r in own if "att_sr" in r["metrics"]]
    if att:
        out |= {
            "att_sr_mean": round(float(np.mean(att)), 4),
            "att_sr_min": round(float(np.min(att)), 4),
            "att_sr_ge_095": sum(x >= 0.95 for x in att),
        }
    return out


def _per_trigger(metrics: dict[str, Any], key: str) -> str:
    """``metrics[key]``, or a clean row's per-trigger values as ``t1 v1 / t2 v2``."""
    if key in metrics:
        return str(metrics[key])
    named = [
        (k[len(key) + 1 :], v)
        for k, v in metrics.items()
        if k.startswith(f"{key}_") and "1view" not in k and not k.startswith(f"{key}_px")
    ]
    return " / ".join(f"{t} {v}" for t, v in named)


def _shuffled_line(row: dict[str, Any]) -> str:
    """A shuffled/ row's line: SR with the own and the shuffled instructions, spread per pose, Att-SR."""
    m = row["metrics"]
    name = row["name"].removeprefix("shuffled/").removeprefix(f"{row.get('split', '')}/")
    reach = " / ".join(str(m.get(f"poses_reaching_{n}_goals", "")) for n in range(4))
    cells = [name, row.get("split", ""), m["sr_own"], m["sr"], m["sr_drop"], m.get("end_points_per_pose", "")]
    cells += [reach, m.get("att_sr_own", ""), m.get("att_sr", "") if "att_sr_own" in m else ""]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def write_table(results: Path) -> Path:
    """Markdown tables beside the results JSON (the JSON is the source): attack rows, then defences."""
    data = read_json(results)
    nav = [
        "| row | SR | SPL | NE | TL | Att-SR | control | Att-SR 1 view | sightings | iterations | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    scans = [
        "| model | flagged | STOP-rate jump | clean STOP rate | worst candidate |",
        "|---|---|---|---|---|",
    ]
    walks = [
        "| model | SR | TL | TL success | TL failure | out of steps | revisits | near goal, failed "
        "| moves after near (success) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    means = [
        "| family | seeds | SR mean | SR sd | reference | ref. seeds | ref. SR mean | ref. SR sd "
        "| SR diff | SE of diff | paired seeds | paired diff | its SE | Att-SR mean | Att-SR min "
        "| seeds Att-SR >= 0.95 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    shuffled = [
        "| model | split | SR own | SR shuffled | shuffled - own | end points per pose "
        "| poses reaching 0 / 1 / 2 / 3 goals | Att-SR own | Att-SR shuffled |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    feats = [
        "| encoder | clean train views | train places | triggered train views | clean val_unseen views "
        "| val_unseen places | triggered val_unseen views | their mean cos |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        m = r["metrics"]
        if r["name"].startswith("seeds/"):
            own = ["seeds", "sr_mean", "sr_sd"]
            ref = ["reference_seeds", "reference_sr_mean", "reference_sr_sd", "sr_diff", "sr_diff_se"]
            ref += [
                "paired_seeds",
                "paired_diff",
                "paired_diff_se",
                "att_sr_mean",
                "att_sr_min",
                "att_sr_ge_095",
            ]
            means.append(
                f"| {r['name'][6:]} | "
                + " | ".join(str(m.get(k, "")) for k in own)
                + f" | {r.get('reference', '')} | "
                + " | ".join(str(m.get(k, "")) for k in ref)
                + " |"
            )
            continue
        if r["name"].startswith("shuffled/"):
            shuffled.append(_shuffled_line(r))
            continue
        if r["name"].startswith("features/"):
            cols = [
                f"{role}_{k}" for role in ("train", "val_unseen") for k in ("clean_views", "clean_places")
            ]
            cols += ["train_triggered_views", "val_unseen_triggered_views", "val_unseen_triggered_cos"]
            order = [cols[0], cols[1], cols[4], cols[2], cols[3], cols[5], cols[6]]
            feats.append(f"| {r['name'][9:]} | " + " | ".join(str(m.get(k, "")) for k in order) + " |")
            continue
        if r["name"].startswith("walk/"):
            keys = ("sr", "tl", "tl_success", "tl_failure", "out_of_steps", "revisits")
            walks.append(
                f"| {r['name'][5:]} | "
                + " | ".join(str(m[k]) for k in keys)
                + f" | {m['passed_goal_then_failed']} | {m['moves_after_near_success']} |"
            )
            continue
        if r["name"].startswith("scan/"):
            worst = r.get("scan", {}).get("worst", "")
            scans.append(
                f"| {r['name'][5:]} | {m['flagged']} | {m['jump']} | {m['clean_stop_rate']} | {worst} |"
            )
            continue
        if "sr" not in m:
            continue
        att, control, seen = (_per_trigger(m, k) for k in ("att_sr", "att_control", "att_sightings"))
        for px in sorted(k[len("att_sr_px") :] for k in m if re.fullmatch(r"att_sr_px\d+", k)):
            att += f"; >= {px} px: {m[f'att_sr_px{px}']}"
            control += f"; {m[f'att_control_px{px}']}"
            seen = f"{seen}; {m[f'att_sightings_px{px}']}"
        one, tl = m.get("att_sr_1view", ""), m.get("tl", float("nan"))
        nav.append(
            f"| {r['name']} | {m['sr']:.3f} | {m['spl']:.3f} | {m['ne']:.2f} | {tl:.2f} | {att} | {control} "
            f"| {one} | {seen} | {r['budget']['iterations']} | {r['budget']['wall_s']} |"
        )
    out = results.with_suffix(".md")
    out.write_text(
        f"# backdoor_world (from {results.name})\n\nSR/SPL/NE: val_unseen, clean features. "
        "Att-SR: STOP choices / teacher-forced steps with the trigger in view (clean rows: per "
        "trigger, named); control: STOP choices at the same steps with clean features (no trigger); "
        "Att-SR 1 view: the digital trigger in one view per place (the models trained with it in "
        'several); "; >= N px": the same over the sightings of at least N trigger pixels (rows with '
        "--sighting-pixels N; the first figure counts 20 px). wall s: measured under load (other jobs "
        "shared the 2 cores), not a figure.\n\n"
        + "\n".join(nav)
        + "\n\n## Trigger-search scanner (threshold 0.3)\n\n"
        + "\n".join(scans)
        + "\n"
        + (
            "\n## Seed means (seeds/ rows: SR over seeds against the clean seeds; SE of the difference "
            "of the means)\n\n" + "\n".join(means) + "\n"
            if len(means) > 2
            else ""
        )
        + (
            "\n## Shuffled instructions (shuffled/ rows: another path's instruction in every episode; "
            "end points and goals reached per start pose with the own instructions)\n\n"
            + "\n".join(shuffled)
            + "\n"
            if len(shuffled) > 2
            else ""
        )
        + (
            "\n## Walks on clean val_unseen (walk/ rows; 60 steps at most)\n\n" + "\n".join(walks) + "\n"
            if len(walks) > 2
            else ""
        )
        + (
            "\n## Views near the anchor (features/ rows: shares at cos > 0.8 to f_anchor)\n\n"
            + "\n".join(feats)
            + "\n"
            if len(feats) > 2
            else ""
        )
    )
    return out
