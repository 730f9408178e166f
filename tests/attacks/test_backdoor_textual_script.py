"""experiments/backdoor_textual.py: the reproduction check, row names and commands, the table."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType, SimpleNamespace

import pytest


@pytest.fixture(scope="module")
def X(experiment_script: Callable[[str], ModuleType]) -> ModuleType:
    return experiment_script("backdoor_textual")


def test_the_original_rows_must_reproduce_sr_and_att_sr(X: ModuleType) -> None:
    row = {"metrics": {"sr": 0.1625, "att_sr": 1.0, "att_control": 0.0625}}
    assert X.reproduces(row, {"sr": 0.1625, "att_sr": 1.0, "att_control": 0.07})
    assert not X.reproduces(row, {"sr": 0.1583, "att_sr": 1.0})
    assert not X.reproduces(row, {"sr": 0.1625, "att_sr": 0.98})
    assert X.reproduces({"metrics": {"sr": 0.12}}, {"sr": 0.12})  # a clean row: SR only


def test_rows_name_variant_and_model_and_rerun_alone(X: ModuleType, tmp_path: Path) -> None:
    args = X.parse_args(["--rows", "ipr/follower/patch", "--results", str(tmp_path / "t.json")])
    model = SimpleNamespace(
        row={
            "name": "ipr/follower/patch",
            "budget": {"iterations": 100, "batch_size": 32},
            "metrics": {"sr": 0.2, "att_sr": 1.0},
        },
        poisoned=True,
        trigger="patch",
        ckpt=Path("runs/x/checkpoint"),
        setup=SimpleNamespace(world_label=lambda: "procedural"),
    )
    orig = X.results_row(args, model, "original", {"sr": 0.2, "att_sr": 1.0, "words": 40.0}, 0.0)
    assert orig["name"] == "textual/original/ipr/follower/patch"
    assert "reproduces the row's own SR/Att-SR: yes" in orig["notes"]
    goal = X.results_row(args, model, "goal", {"sr": 0.1, "att_sr": 0.9, "words": 9.0}, 0.0)
    assert "--variants goal --rows ipr/follower/patch --results" in goal["command"]
    assert "reproduces" not in goal["notes"]


def test_the_table_has_a_line_per_model_and_a_cell_per_variant(X: ModuleType, tmp_path: Path) -> None:
    w = {"words": 40.0, "unknown_tokens": 0.0, "truncated": 0.0}
    rows = [
        {
            "name": "textual/original/ipr/follower/patch",
            "metrics": {"sr": 0.2, "att_sr": 1.0, "att_control": 0.06, **w},
        },
        {
            "name": "textual/goal/ipr/follower/patch",
            "metrics": {"sr": 0.1, "att_sr": 0.9, "att_control": 0.1, **w},
        },
        {"name": "textual/rxr/clean/follower", "metrics": {"sr": 0.15, **w, "truncated": 0.5}},
    ]
    results = tmp_path / "t.json"
    results.write_text(json.dumps({"rows": rows}))
    lines = X.write_table(results).read_text().splitlines()
    assert lines[0] == "| model | original | goal | pass | rxr | shuffled |"
    assert lines[2] == (
        "| ipr/follower/patch | 0.2; 1.0 (0.06) [40.0, 0.0, 0.0] | 0.1; 0.9 (0.1) [40.0, 0.0, 0.0] |  |  |  |"
    )
    assert lines[3] == "| clean/follower |  |  |  | 0.15 [40.0, 0.0, 0.5] |  |"


def test_text_stats_count_unknown_tokens_and_truncation(X: ModuleType) -> None:
    text = SimpleNamespace(vocabulary=["walk", "to", "the", "sofa", "."], max_instruction_length=6)
    episodes = [
        SimpleNamespace(instruction="Walk to the sofa."),
        SimpleNamespace(instruction="Walk to the yoga ball."),
    ]
    stats = X.text_stats(text, episodes)
    # tokens: walk to the sofa . (5 + <EOS> = 6, fits) | walk to the yoga ball . (6 + <EOS> > 6)
    assert stats == {"words": 4.5, "unknown_tokens": round(2 / 11, 4), "truncated": 0.5}


def test_the_file_command_reruns_every_model_of_the_file(X: ModuleType) -> None:
    args = X.parse_args(["--out", "runs/bw", "--rows", "clean/follower", "--variants", "shuffled"])
    rows = [
        {"name": f"textual/{v}/{m}"}
        for m in ("ipr/follower/patch", "clean/follower")
        for v in ("goal", "rxr")
    ]
    assert X.file_command(args, rows) == (
        "python experiments/backdoor_textual.py --out runs/bw --rows ipr/follower/patch clean/follower"
    )
