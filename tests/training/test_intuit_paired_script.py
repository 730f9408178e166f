"""experiments/intuit_paired.py: rows paired by seed, the committed margin rule, goals beyond the first."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType


def _episode(goal: float, end: float, sr: float, start: float = 0.0) -> dict:
    """One scored episode on a line: start, goal and end at these x positions."""
    return {
        "scan": "s",
        "start_position": [start, 0, 0],
        "start_rotation": [0, 0, 0, 1],
        "goal_position": [goal, 0, 0],
        "end_position": [end, 0, 0],
        "sr": sr,
    }


def test_seeds_pair_and_the_rule_needs_every_seed_positive(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    X = experiment_script("intuit_paired")
    rows = [
        {"name": "cma/law/tf/i1@300", "world": "w", "metrics": {"sr": 0.30}},
        {"name": "cma/law/tf/i1@300/seed1", "world": "w", "metrics": {"sr": 0.20}},
        {"name": "seq2seq@300", "world": "w", "metrics": {"sr": 0.10}},
        {"name": "seq2seq@300/seed1", "world": "w", "metrics": {"sr": 0.25}},
        {"name": "seq2seq@300", "world": "other", "metrics": {"sr": 0.9}},
    ]
    results = tmp_path / "r.json"
    results.write_text(json.dumps({"rows": rows}))
    got = X.seed_rows(results, "w")
    assert (
        got["cma/law/tf/i1@300"] == {0: {"sr": 0.30}, 1: {"sr": 0.20}} and got["seq2seq@300"][0]["sr"] == 0.10
    )
    assert (
        X.row_key("seq2seq", 150) == "seq2seq"
        and X.run_folder("cma/law/tf/i1", 450, 2) == "cma_law_tf_i1_at450_seed2"
    )
    mean, se = X.paired([20.0, -5.0])
    assert mean == 7.5 and abs(se - 12.5) < 1e-9
    assert X.clear_margin([20.0, -5.0]) == {
        "mean >= 5": True,
        "> 2 SE": False,
        "positive on every seed": False,
    }
    assert all(X.clear_margin([6.0, 6.5, 7.0]).values())


def test_extra_goals_count_goals_beyond_the_first_per_start_pose(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    X = experiment_script("intuit_paired")

    def ep(start: float, goal: float, sr: float) -> dict:
        return _episode(goal, goal, sr, start)

    pose_a = [ep(0, 10, 1), ep(0, 20, 1), ep(0, 30, 1), ep(0, 10, 1)]  # 3 goals reached: 2 beyond the first
    pose_b = [ep(5, 10, 0), ep(5, 20, 1)]  # 1 goal: none beyond
    assert X.extra_goals(pose_a + pose_b) == 2 and X.extra_goals([ep(0, 1, 0)]) == 0


def test_any_pair_of_rows_compares_both_ways(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType], capsys
) -> None:
    X = experiment_script("intuit_paired")
    assert X.parse_args([]).pair == [(X.CMA, X.SEQ)]
    rows = []
    for seed, (i1, i15) in enumerate([(0.30, 0.20), (0.25, 0.18), (0.28, 0.21)]):
        tail = f"/seed{seed}" if seed else ""
        for name, sr in (("cma/law/tf/i1", i1), ("cma/law/tf/i15/decay", i15)):
            metrics = dict.fromkeys(("sr", "sr_stop", "spl"), sr)
            rows.append({"name": f"{name}@300{tail}", "world": "w", "metrics": metrics})
    results = tmp_path / "r.json"
    results.write_text(json.dumps({"rows": rows}))
    args = X.parse_args(["--results", str(results), "--world", "w", "--budgets", "300",
                         "--pair", "cma/law/tf/i15/decay", "cma/law/tf/i1"])
    assert args.pair == [("cma/law/tf/i15/decay", "cma/law/tf/i1")]
    X.compare(args, X.seed_rows(results, "w"), *args.pair[0])
    out = capsys.readouterr().out
    assert "seeds with every row: [0, 1, 2]" in out and "TF@300" in out and "-8.0 (SE" in out
    fail, win = "'mean >= 5': False, '> 2 SE': False, 'positive on every seed': False", "'mean >= 5': True"
    assert f"rule, A over B: {{{fail}}}" in out and "rule, B over A: {" + win in out


def test_goal_choice_counts_the_ends_near_another_goal_of_the_start_pose(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    X = experiment_script("intuit_paired")
    ep = _episode
    blind = [ep(10, 10.5, 1), ep(20, 10.5, 0), ep(30, 10.5, 0)]  # one place for every instruction
    assert X.goal_choice(blind) == (1 / 3, 2 / 3)
    reader = [ep(10, 10.5, 1), ep(20, 19.0, 1), ep(30, 24.0, 0)]  # the miss ends 6 m from either goal
    assert X.goal_choice(reader) == (2 / 3, 0.0)
    assert X.goal_choice([ep(10, 22.9, 0), ep(20, 40.0, 0)]) == (0.0, 0.5)  # 2.9 m from the other goal


def test_plain_rows_of_another_budget_are_found_under_it(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    X = experiment_script("intuit_paired")
    assert X.row_key("seq2seq", 600, plain=600) == "seq2seq"
    assert X.row_key("seq2seq", 150, plain=600) == "seq2seq@150"
    assert X.run_folder("cma/law/tf/i1", 600, 3, plain=600) == "cma_law_tf_i1_seed3"
    assert X.parse_args(["--plain-budget", "600"]).plain_budget == 600
    assert X.parse_args([]).plain_budget == 150
