"""The follower recipe of ``vlnkit demo``: trained on a world, selected on val_seen, run on val_unseen."""

from __future__ import annotations

import json
from pathlib import Path

from vlnkit.datasets import load_episodes
from vlnkit.demo import run_demo
from vlnkit.evaluation import SUMMARY_KEYS
from vlnkit.training.recipes import WorldFollowerRecipe


def test_demo_trains_a_follower_on_objects_and_rooms(tmp_path: Path) -> None:
    recipe = WorldFollowerRecipe(iterations=4, batch_size=4, eval_every=2)
    metrics = run_demo(tmp_path, houses=3, recipe=recipe, log=lambda _: None)
    assert set(SUMMARY_KEYS) <= set(metrics["follower"])
    assert json.loads((tmp_path / "metrics.json").read_text()) == metrics
    run = tmp_path / "follower_run"
    assert [p["iteration"] for p in json.loads((run / "curve.json").read_text())] == [2, 4]  # learning curve
    stored = json.loads((run / "config.json").read_text())
    assert stored["data"]["regions"] == str(tmp_path / "world" / "regions")
    assert stored["model"]["features"]["use_regions"] and stored["model"]["features"]["use_objects"]
    records = json.loads((tmp_path / "submissions" / "follower.json").read_text())
    unseen = load_episodes(tmp_path / "world" / "r2r" / "R2R_val_unseen.json")
    assert sorted(r["instr_id"] for r in records) == sorted(e.instr_id for e in unseen)
