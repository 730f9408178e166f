"""Baselines on real R2R val_seen: Stop and Shortest reproduce the official outputs exactly."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vlnkit.agents import RandomAgent, run_baseline
from vlnkit.datasets import load_episodes
from vlnkit.datasets.submission import parse_submission
from vlnkit.errors import UnknownNameError
from vlnkit.evaluation import score_submission

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def val_seen(data_root: Path):
    return load_episodes(data_root / "r2r" / "R2R_val_seen.json")


def _official(data_root: Path, name: str) -> dict:
    path = data_root / "r2r_baselines" / f"val_seen_{name}_agent.json"
    return {r["instr_id"]: r["trajectory"] for r in json.loads(path.read_text())}


@pytest.mark.parametrize("name", ["stop", "shortest"])
def test_matches_official_trajectories_exactly(name, val_seen, real_scenes, data_root: Path) -> None:
    ours = {r["instr_id"]: r["trajectory"] for r in run_baseline(name, val_seen, real_scenes)}
    official = _official(data_root, name)
    assert ours.keys() == official.keys()
    mismatched = [k for k in official if ours[k] != official[k]]
    assert mismatched == []


def test_random_lands_near_the_published_agent(val_seen, real_scenes) -> None:
    records = run_baseline("random", val_seen, real_scenes, seed=0)
    _, summary = score_submission(parse_submission(records, "random"), val_seen, real_scenes)
    # Anderson et al. 2018 report SR 15.9% (val_seen); the official file scores OSR 21.1%.
    assert 0.12 <= summary["sr"] <= 0.20
    assert 0.17 <= summary["osr"] <= 0.25
    assert max(len(r["trajectory"]) for r in records) <= 31  # start + at most 30 actions


def test_random_is_seeded(val_seen, real_scenes) -> None:
    a = run_baseline("random", val_seen[:40], real_scenes, seed=3)
    b = run_baseline("random", val_seen[:40], real_scenes, seed=3)
    c = run_baseline("random", val_seen[:40], real_scenes, seed=4)
    assert a == b and a != c


def test_random_agent_rule() -> None:
    agent = RandomAgent(seed=0)
    obs = {"viewpoint": np.zeros(3), "navigable_count": np.array([3, 1, 2])}
    agent.begin(obs)
    agent.steps = np.array([-1, 0, 5])
    actions = agent.act(obs)
    assert actions.tolist() == [[0, 1, 0], [0, 1, 0], [-1, 0, 0]]  # turn, blocked -> turn, stop
    assert agent.steps.tolist() == [0, 0, 5]


def test_unknown_baseline_lists_known(val_seen, real_scenes) -> None:
    with pytest.raises(UnknownNameError, match=r"known: random, shortest, stop.*did you mean 'random'"):
        run_baseline("randm", val_seen[:2], real_scenes)


def test_cli_baseline_then_score(data_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "shortest.json"
    common = ["--episodes", str(data_root / "r2r" / "R2R_val_seen.json"),
              "--connectivity", str(data_root / "mp3d" / "connectivity")]
    cli = [sys.executable, "-m", "vlnkit.cli.main"]
    subprocess.run([*cli, "baseline", "shortest", *common, "--out", str(out)], check=True,
                   capture_output=True)
    printed = subprocess.run([*cli, "score", str(out), *common], check=True, capture_output=True, text=True)
    summary = json.loads(printed.stdout)
    assert summary["sr"] == 1.0 and summary["spl"] == 1.0 and round(summary["tl"], 6) == 10.185449


def test_cli_error_is_one_line(data_root: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('[{"instr_id": "1_0", "trajectory": [["x", 0, 0]]}, ')
    proc = subprocess.run(
        [sys.executable, "-m", "vlnkit.cli.main", "score", str(bad),
         "--episodes", str(data_root / "r2r" / "R2R_val_seen.json"),
         "--connectivity", str(data_root / "mp3d" / "connectivity")],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("vlnkit: error: ") and "bad.json: malformed JSON" in proc.stderr
    assert "Traceback" not in proc.stderr
