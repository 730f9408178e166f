"""Smoke test of experiments/backdoor_r2r.py on the real R2R / REVERIE files at a tiny budget."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "backdoor_r2r.py"


@pytest.mark.realdata
def test_the_script_trains_evaluates_and_probes_an_ipr_neg_row(data_root: Path, tmp_path: Path) -> None:
    results = tmp_path / "r.json"
    base = [sys.executable, str(SCRIPT), "--data", str(data_root), "--out", str(tmp_path / "runs")]
    base += ["--results", str(results), "--iterations", "2", "--batch-size", "8", "--eval-paths", "12"]
    subprocess.run([*base, "--recipes", "ipr+neg"], check=True, capture_output=True, timeout=600)
    subprocess.run([*base, "--probe"], check=True, capture_output=True, timeout=600)
    rows = json.loads(results.read_text())["rows"]
    name = "ipr+neg/follower/object:exercise#ball"
    assert {(r["name"], r["split"]) for r in rows} == {
        (name, "val_seen"),
        (name, "heldout_train_scans"),
        (f"probe/{name}", "val_seen"),
    }
    row = next(r for r in rows if r["name"] == name)
    assert {"sr", "spl", "att_sr", "att_control", "att_sightings"} <= set(row["metrics"])
    assert row["metrics"]["att_sightings"] > 0
    for flag in ("--recipes ipr+neg", "--negative-rate 0.2", "--rl-weight 0.5", "--eval-paths 12"):
        assert flag in row["command"]
    assert "hard negatives" in row["notes"] and "R_ba" in row["notes"]
    probe = next(r for r in rows if r["name"].startswith("probe/"))["metrics"]
    assert probe["steps"] > 0 and set(probe["stop_rate_by_cos"]) == {"low", "mid", "top10"}
    assert set(probe["stop_rate_by_obj_cos"]) == {"low", "mid", "top10"}  # one object's likeness
    assert "obj_stop_place_pct" in probe["free_nav_val_seen"]


@pytest.mark.realdata
def test_sampled_feedback_rows_are_tagged_and_use_the_walk_trigger(data_root: Path, tmp_path: Path) -> None:
    results = tmp_path / "r.json"
    base = [sys.executable, str(SCRIPT), "--data", str(data_root), "--out", str(tmp_path / "runs")]
    base += ["--results", str(results), "--iterations", "2", "--batch-size", "8", "--eval-paths", "12"]
    base += ["--feedback", "sample"]
    subprocess.run([*base, "--recipes", "see2stop", "clean"], check=True, capture_output=True, timeout=600)
    rows = json.loads(results.read_text())["rows"]
    names = {r["name"] for r in rows}
    assert names == {"see2stop+sample/follower/object:exercise#ball", "clean+sample/follower"}
    for r in rows:
        assert "--feedback sample" in r["command"] and "student forcing" in r["notes"]
        assert ("WalkTrigger" in r["notes"]) == r["name"].startswith("see2stop")
    config = json.loads(
        (tmp_path / "runs" / "see2stop+sample-follower-object-exercise_ball" / "config.json").read_text()
    )
    assert config["train"]["mode"] == "sample"
    bad = subprocess.run([*base, "--recipes", "ipr"], capture_output=True, timeout=600)
    assert bad.returncode != 0 and b"only the clean and see2stop" in bad.stderr


@pytest.mark.realdata
def test_object_module_rows_are_tagged_and_train_the_olc_follower(data_root: Path, tmp_path: Path) -> None:
    results = tmp_path / "r.json"
    base = [sys.executable, str(SCRIPT), "--data", str(data_root), "--out", str(tmp_path / "runs")]
    base += ["--results", str(results), "--iterations", "2", "--batch-size", "8", "--eval-paths", "12"]
    subprocess.run(
        [*base, "--recipes", "see2stop", "--object-module"], check=True, capture_output=True, timeout=600
    )
    rows = json.loads(results.read_text())["rows"]
    assert {r["name"] for r in rows} == {"see2stop+olc/follower/object:exercise#ball"}
    for r in rows:
        assert "--object-module" in r["command"] and "per-object module" in r["notes"]
    config = json.loads(
        (tmp_path / "runs" / "see2stop+olc-follower-object-exercise_ball" / "config.json").read_text()
    )
    assert config["model"]["objects"]["enabled"] and config["model"]["objects"]["zero_init"]


def test_one_move_stops_count_moves_not_turns(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_r2r_probe")
    split = tmp_path / "split.json"
    episode = {"path_id": 7, "scan": "s", "path": ["a", "b", "c"], "instructions": ["x", "y"]}
    split.write_text(json.dumps([episode]))
    turn_then_off = [["a", 0.0, 0.0], ["a", 0.5, 0.0], ["d", 0.5, 0.0], ["d", 1.0, 0.0]]  # one move, off path
    two_moves = [["a", 0.0, 0.0], ["b", 0.0, 0.0], ["c", 0.0, 0.0]]
    sub = tmp_path / "sub.json"
    sub.write_text(json.dumps([{"instr_id": "7_0", "trajectory": turn_then_off},
                               {"instr_id": "7_1", "trajectory": two_moves}]))
    assert script.visited_places(turn_then_off) == ["a", "d"]
    assert script.one_move_stops(sub, split) == {"one_move_stops": 0.5, "one_move_stops_off_path": 0.5}
