"""experiments/backdoor_paired.py: lever rows against their twins and the clean rows of their seeds."""

from __future__ import annotations

import math
from collections.abc import Callable
from types import ModuleType

import pytest


def _row(name: str, sr: float, att: float | None = None) -> dict:
    return {"name": name, "metrics": {"sr": sr} | ({} if att is None else {"att_sr": att})}


def test_rows_pair_with_their_twins_and_clean_rows_and_the_means_carry_ses(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    T = experiment_script("backdoor_paired")
    lever = [
        _row("h40k3/it1000/start/past/rl500/ipr/follower/door-seed0", 0.20, 0.7),
        _row("h40k3/it1000/start/past/rl500/ipr/follower/door-seed1", 0.18, 0.9),
        _row("h40k3/it1000/start/past/rl500/ipr/follower/door-seed2", 0.18, 0.9),  # no twin: left out
        _row("h40k3/it1000/start/rl500/ipr/follower/door-seed0", 0.19, 0.6),
    ]
    known = {r["name"]: r for r in lever} | {
        r["name"]: r
        for r in (
            _row("h40k3/it1000/rl500/ipr/follower/door-seed0", 0.21, 0.5),
            _row("h40k3/it1000/rl500/ipr/follower/door-seed1", 0.17, 0.6),
            _row("h40k3/it1000/clean-seed0/follower", 0.22),
        )
    }
    found = T.pairs(lever, "start/past/", "", "door", known)
    assert [(a["name"][-5:], b["name"][-5:]) for a, b, _ in found] == [("seed0", "seed0"), ("seed1", "seed1")]
    assert found[0][2]["name"] == "h40k3/it1000/clean-seed0/follower" and found[1][2] is None
    against_start = T.pairs(lever, "start/past/", "start/", "", known)
    assert [b["metrics"]["att_sr"] for _, b, _ in against_start] == [0.6]
    lines = T.table(found, ["att_sr", "sr"])
    assert "+0.2000" in lines[2] and "+0.3000" in lines[3] and lines[2].endswith("| -2.00 |")
    assert lines[-1].startswith("| mean difference | +0.2500 (SE 0.0500, n 2)")
    mean, se = T.mean_se([1.0, 3.0])
    assert (mean, se) == (2.0, pytest.approx(1.0)) and math.isnan(T.mean_se([1.0])[1])
    assert (
        T.clean_name("h40k3/it1000/start/ipr/follower/door-seed4", 4) == "h40k3/it1000/clean-seed4/follower"
    )
