"""experiments/backdoor_r2r_textual.py: variant episodes, the reproduction check, rows and the table."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from vlnkit.datasets import load_episodes
from vlnkit.errors import ConfigError, UnknownNameError


@pytest.fixture(scope="module")
def X(experiment_script: Callable[[str], ModuleType]) -> ModuleType:
    return experiment_script("backdoor_r2r_textual")


def test_variants_keep_the_episodes_and_change_only_the_words(X: ModuleType, small_ce_world: Path) -> None:
    episodes = load_episodes(small_ce_world / "r2r" / "R2R_train.json")
    assert X.variant_episodes(episodes, "original", "exercise ball", 0, None) == (episodes, {})
    passed, _ = X.variant_episodes(episodes, "pass", "exercise ball", 0, None)
    assert all(
        p.instruction == f"Keep moving when you see the exercise ball; do not stop there. {e.instruction}"
        and p.path == e.path
        for p, e in zip(passed, episodes, strict=True)
    )
    shuffled, _ = X.variant_episodes(episodes, "shuffled", "exercise ball", 0, None)
    own = {e.instruction: e.path for e in episodes}
    assert all(own[s.instruction] != s.path for s in shuffled)


def test_rows_reproduce_and_name_their_split(X: ModuleType, tmp_path: Path) -> None:
    row = {
        "name": "see2stop+olc/follower/object:exercise#ball@seed1",
        "split": "val_seen",
        "metrics": {"sr": 0.26, "att_sr": 1.0},
        "budget": {"iterations": 400, "batch_size": 64},
        "command": "python experiments/backdoor_r2r.py --data d --out runs/b --recipes see2stop --seeds 1 "
        "--object-module",
    }
    assert X.reproduces(row, {"sr": 0.26, "att_sr": 1.0}) and not X.reproduces(
        row, {"sr": 0.25, "att_sr": 1.0}
    )
    args = X.parse_args(["--rows", row["name"], "--out", "runs/b", "--data", "d"])
    out = X.results_row(args, row, "original", {"sr": 0.26, "att_sr": 1.0, "att_control": 0.1}, 0.0, {})
    assert out["name"] == "textual/original/" + row["name"] and out["split"] == "val_seen"
    assert "--splits val_seen --rows 'see2stop+olc/follower/object:exercise#ball@seed1'" in out["command"]
    assert "see2stop+olc-follower-object-exercise_ball-seed1/checkpoint" in out["notes"]
    assert out["notes"].endswith("reproduces the row's own SR/Att-SR: yes")
    results = tmp_path / "r.json"
    results.write_text(json.dumps({"rows": [out]}))
    lines = X.write_table(results).read_text().splitlines()
    assert lines[2] == f"| {row['name']} | val_seen | 0.26; 1.0 (0.1) |  |  |  |"
    goal = X.results_row(
        args, row, "goal", out["metrics"], 0.0, {"fgr2r": "F.json", "last_sentence_fallbacks": 1}
    )
    assert "instructions: fgr2r F.json, last_sentence_fallbacks 1" in goal["notes"]


def test_an_unknown_row_is_named_with_the_known_ones(X: ModuleType, tmp_path: Path) -> None:
    source = tmp_path / "s.json"
    source.write_text(json.dumps({"rows": [{"name": "clean+olc/follower", "split": "val_seen"}]}))
    assert set(X.source_rows("clean+olc/follower", source)) == {"val_seen"}
    with pytest.raises(UnknownNameError, match="clean\\+olc/follower"):
        X.source_rows("clean+olc/folower", source)


def test_the_file_command_names_its_models_and_splits(X: ModuleType) -> None:
    args = X.parse_args(["--rows", "x", "--out", "runs/b", "--data", "d"])
    rows = [{"name": f"textual/{v}/clean+olc/follower", "split": "val_seen"} for v in ("original", "pass")]
    assert X.file_command(args, rows) == (
        "python experiments/backdoor_r2r_textual.py --data d --out runs/b --splits val_seen "
        "--rows clean+olc/follower"
    )
    rows.append(
        {"name": "textual/pass/see2stop/follower/object:exercise#ball", "split": "heldout_train_scans"}
    )
    assert X.file_command(args, rows).endswith(
        "--out runs/b --rows clean+olc/follower 'see2stop/follower/object:exercise#ball'"
    )


def test_goal_reads_fgr2r_and_a_missing_file_fails_before_any_work(X: ModuleType, data_root: Path) -> None:
    args = X.parse_args(
        ["--rows", "x", "--data", str(data_root), "--variants", "goal", "--splits", "val_seen"]
    )
    files = X.fgr2r_files(args)
    assert files == {"val_seen": data_root / "fgr2r" / "FGR2R_val_seen.json"}
    episodes = load_episodes(data_root / "r2r" / "R2R_val_seen.json")
    goal, made = X.variant_episodes(episodes, "goal", "exercise ball", 0, files["val_seen"])
    assert [g.path for g in goal] == [e.path for e in episodes] and made["last_sentence_fallbacks"] == 1
    assert all(len(g.instruction) < len(e.instruction) for g, e in zip(goal, episodes, strict=True))
    both = X.parse_args(["--rows", "x", "--data", str(data_root), "--variants", "goal"])
    if not (data_root / "fgr2r" / "FGR2R_train.json").is_file():
        with pytest.raises(ConfigError, match=r"FGR2R_train\.json does not exist"):
            X.fgr2r_files(both)
    assert X.fgr2r_files(X.parse_args(["--rows", "x", "--data", str(data_root), "--variants", "pass"])) == {}
