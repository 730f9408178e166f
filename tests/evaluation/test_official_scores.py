"""Golden numbers: the official R2R eval.py on the official baseline outputs (val_seen).

The figures are those of Matterport3DSimulator's tasks/R2R/eval.py on the files in
shared/data/r2r_baselines (TL, NE, OSR, SR, SPL to 6 decimals). Regenerate our side with
``vlnkit score $VLNKIT_DATA/r2r_baselines/val_seen_random_agent.json --episodes r2r/R2R_val_seen.json``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vlnkit.datasets import load_episodes
from vlnkit.datasets.submission import read_submission
from vlnkit.evaluation import ScoreConfig, score_submission

pytestmark = pytest.mark.realdata

OFFICIAL = {
    "random": {"tl": 9.646732, "ne": 9.464856, "osr": 0.210784, "sr": 0.155882, "spl": 0.144585},
    "shortest": {"tl": 10.185449, "ne": 0.0, "osr": 1.0, "sr": 1.0, "spl": 1.0},
    "stop": {"tl": 0.0, "ne": 10.185449, "osr": 0.0, "sr": 0.0, "spl": 0.0},
}


@pytest.fixture(scope="module")
def val_seen(data_root: Path):
    return load_episodes(data_root / "r2r" / "R2R_val_seen.json")


@pytest.mark.parametrize("agent", sorted(OFFICIAL))
def test_official_numbers_to_six_decimals(agent, val_seen, data_root: Path, real_scenes) -> None:
    sub = read_submission(data_root / "r2r_baselines" / f"val_seen_{agent}_agent.json")
    _scores, summary = score_submission(sub, val_seen, real_scenes)
    assert summary["num_episodes"] == 1020  # eval.py scores path_id_0..2 only
    for key, value in OFFICIAL[agent].items():
        assert round(summary[key], 6) == value, key


def test_shortest_agent_is_perfect_on_path_metrics(val_seen, data_root: Path, real_scenes) -> None:
    sub = read_submission(data_root / "r2r_baselines" / "val_seen_shortest_agent.json")
    _scores, summary = score_submission(sub, val_seen, real_scenes)
    assert summary["ndtw"] == pytest.approx(1.0) and summary["cls"] == pytest.approx(1.0)
    assert summary["sdtw"] == pytest.approx(1.0)


def test_all_instructions_scores_the_extra_one(val_seen, data_root: Path, real_scenes) -> None:
    sub = read_submission(data_root / "r2r_baselines" / "val_seen_stop_agent.json")
    _, summary = score_submission(sub, val_seen, real_scenes, ScoreConfig(max_instructions_per_path=None))
    assert summary["num_episodes"] == 1021


def test_cli_score_prints_json(data_root: Path, tmp_path: Path) -> None:
    per_episode = tmp_path / "per.csv"
    out = subprocess.run(
        [sys.executable, "-m", "vlnkit.cli.main", "score",
         str(data_root / "r2r_baselines" / "val_seen_random_agent.json"),
         "--episodes", str(data_root / "r2r" / "R2R_val_seen.json"),
         "--connectivity", str(data_root / "mp3d" / "connectivity"),
         "--per-episode", str(per_episode)],
        capture_output=True, text=True, check=True,
    )
    summary = json.loads(out.stdout)
    for key in ("num_episodes", "tl", "ne", "sr", "osr", "spl", "ndtw", "sdtw", "cls"):
        assert key in summary
    assert round(summary["spl"], 6) == OFFICIAL["random"]["spl"]
    assert len(per_episode.read_text().splitlines()) == 1021  # header + 1020 rows
