"""Continuous (VLN-CE) submissions scored on a small built world, end to end and on bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlnkit.datasets import Episode, read_r2r_ce
from vlnkit.errors import DataFormatError, SubmissionError
from vlnkit.evaluation.continuous import continuous_score, summarize_continuous
from vlnkit.evaluation.continuous_scorer import (
    SUBMISSION_KEYS,
    parse_continuous_submission,
    score_continuous_submission,
)
from vlnkit.scenes.procedural.coords import habitat_to_matterport, matterport_to_habitat
from vlnkit.scenes.procedural.worldmaps import WorldMaps

CLI = [sys.executable, "-m", "vlnkit.cli.main"]


@pytest.fixture(scope="module")
def world(small_ce_world: Path) -> Path:
    return small_ce_world


def _split(world: Path) -> Path:
    return world / "r2r_ce" / "val_unseen" / "val_unseen.json.gz"


@pytest.fixture(scope="module")
def episodes(world: Path) -> list[Episode]:
    path = _split(world)
    eps = read_r2r_ce(path, gt_path=path.with_name("val_unseen_gt.json.gz"))
    assert eps
    return eps


def _steps(points: list[Any]) -> list[dict[str, Any]]:
    return [{"position": list(p), "heading": 0.0, "stop": k == len(points) - 1} for k, p in enumerate(points)]


def _shortest(world: Path, ep: Episode) -> list[dict[str, Any]]:
    """The occupancy map's geodesic path from start to goal, as VLN-CE steps in Habitat coordinates."""
    info = ep.continuous
    assert info is not None
    sx, sy, z = habitat_to_matterport(info.start_position)
    gx, gy, _ = habitat_to_matterport(info.goal_position)
    occ = WorldMaps(world)[(ep.scan, round(z / 3.0))]
    cells = occ.geodesic_path((sx, sy), (gx, gy))  # (P, 2)
    return _steps([matterport_to_habitat((x, y, z)) for x, y in [(sx, sy), *cells.tolist()]])


def _score_cli(world: Path, sub: dict[str, Any], tmp_path: Path, name: str) -> dict[str, float]:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(sub))
    out = subprocess.run([*CLI, "score", str(path), "--episodes", str(_split(world)), "--world", str(world)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_shortest_path_scores_sr_1_and_staying_far_lower(world: Path, episodes, tmp_path: Path) -> None:
    shortest = _score_cli(world, {e.instr_id: _shortest(world, e) for e in episodes}, tmp_path, "shortest")
    assert tuple(shortest) == SUBMISSION_KEYS  # num_episodes, tl, ne, oe, sr, osr, spl, ndtw, sdtw, steps
    assert shortest["num_episodes"] == len(episodes)
    assert shortest["sr"] == 1.0 and shortest["ne"] < 0.1 and shortest["spl"] > 0.95
    stay = {e.instr_id: _steps([e.continuous.start_position]) for e in episodes if e.continuous}
    stayed = _score_cli(world, stay, tmp_path, "stay")
    assert stayed["sr"] == 0.0 and stayed["tl"] == 0.0 and stayed["ndtw"] < shortest["ndtw"]


def test_ground_truth_locations_follow_the_reference(world: Path, episodes) -> None:
    sub = {e.instr_id: _steps(e.continuous.gt_locations) for e in episodes if e.continuous}
    parsed = parse_continuous_submission(sub, "gt.json")
    scores, summary = score_continuous_submission(parsed, episodes, WorldMaps(world))
    assert all(s.ndtw == 1.0 for s in scores)  # the reference is these very locations
    assert summary["sr"] >= 0.75  # the waypoint follower's ground truth mostly arrives


def test_gt_summary_golden(world: Path, episodes) -> None:
    # Regenerate: build the small_ce_world fixture (tests/conftest.py), then print
    # score_continuous_submission(...)[1] for the gt submission.
    sub = {e.instr_id: _steps(e.continuous.gt_locations) for e in episodes if e.continuous}
    parsed = parse_continuous_submission(sub, "gt")
    _, summary = score_continuous_submission(parsed, episodes, WorldMaps(world))
    assert summary == pytest.approx(GT_GOLDEN, abs=1e-6)


# The ground truth of small_ce_world's val_unseen (12 episodes): on the reference (nDTW 1) and at
# the goal, but longer than the geodesic (the waypoint follower passes every viewpoint of the path).
GT_GOLDEN = {"num_episodes": 12, "tl": 8.75, "ne": 0.0875, "oe": 0.0875, "sr": 1.0, "osr": 1.0,
             "spl": 0.740741, "ndtw": 1.0, "sdtw": 1.0, "steps": 60.5}


def test_stop_cuts_the_trajectory(world: Path, episodes) -> None:
    ep = episodes[0]
    steps = _shortest(world, ep)
    early = [dict(s, stop=False) for s in steps]
    early[0]["stop"] = True  # stopped at once: the rest is not walked
    parsed = parse_continuous_submission({ep.instr_id: early}, "early.json")
    assert parsed[ep.instr_id].shape == (1, 3)


def test_hand_computed_continuous_metrics() -> None:
    # walked A(0,0,0) A B(3,0,0) C(3,4,0): TL 0 + 3 + 4 = 7; deduplicated A, B, C.
    # reference A, B, (3,3,0): cells (A,A) 0, (B,B) 0, (C,(3,3,0)) 1 -> DTW 1, nDTW = exp(-1 / (3 * 3)).
    pos = np.array([[0, 0, 0], [0, 0, 0], [3, 0, 0], [3, 4, 0]], dtype=float)
    ref = np.array([[0, 0, 0], [3, 0, 0], [3, 3, 0]], dtype=float)
    ok = continuous_score("a", pos, np.array([5.0, 5.0, 2.5, 1.0]), 6.0, ref)
    # ends 1.0 m from the goal: success; SPL = 6 / max(6, 7) = 6/7
    assert (ok.tl, ok.ne, ok.oe, ok.sr, ok.osr, ok.steps) == (7.0, 1.0, 1.0, 1.0, 1.0, 3)
    assert ok.spl == pytest.approx(6 / 7) and ok.ndtw == pytest.approx(math.exp(-1 / 9))
    assert ok.sdtw == ok.ndtw
    # ends exactly 3.0 m away: failure (strict), but passed 2.5 m: oracle success
    near = continuous_score("b", pos, np.array([5.0, 5.0, 2.5, 3.0]), 6.0, ref)
    assert (near.sr, near.osr, near.spl, near.sdtw, near.oe) == (0.0, 1.0, 0.0, 0.0, 2.5)
    summary = summarize_continuous([ok, near])
    assert summary["spl"] == pytest.approx(3 / 7) and summary["ne"] == 2.0 and summary["oe"] == 1.75
    assert summary["sdtw"] == pytest.approx(math.exp(-1 / 9) / 2) and summary["osr"] == 1.0
    # start at the goal and stay: shortest 0, length 0 -> SPL 1
    home = continuous_score("c", pos[:1], np.array([0.0]), 0.0, pos[:1])
    assert (home.sr, home.spl, home.ndtw, home.tl) == (1.0, 1.0, 1.0, 0.0)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"7": []}, r"bad.json: record 7: expected a non-empty list of steps"),
        ({"7": [3]}, r"bad.json: record 7: entry 0: expected an object"),
        ({"7": [{"position": [0, 1], "heading": 0, "stop": True}]},
         r"bad.json: record 7: field 'position': entry 0: expected 3 finite numbers"),
        ({"7": [{"position": [0, 1, 2], "heading": "n", "stop": True}]},
         r"record 7: field 'heading': entry 0"),
        ({"7": [{"position": [0, 1, 2], "heading": 0.0, "stop": False},
                {"position": [0, 1, 2], "heading": 0.0}]},
         r"record 7: field 'stop': entry 1: expected true or false"),
    ],
)
def test_malformed_submission_names_file_record_and_field(data: Any, match: str) -> None:
    with pytest.raises(DataFormatError, match=match):
        parse_continuous_submission(data, "bad.json")


def test_missing_unknown_ids_and_missing_world(world: Path, episodes, tmp_path: Path) -> None:
    sub = {e.instr_id: _steps([e.continuous.start_position]) for e in episodes if e.continuous}
    parsed = parse_continuous_submission(sub, "s")
    with pytest.raises(SubmissionError, match=r"not provided for 1 episode id"):
        score_continuous_submission(dict(list(parsed.items())[1:]), episodes, WorldMaps(world))
    with pytest.raises(SubmissionError, match=r"not in the episodes: nope"):
        score_continuous_submission({**parsed, "nope": parsed[episodes[0].instr_id]}, episodes,
                                    WorldMaps(world))
    path = tmp_path / "sub.json"
    path.write_text(json.dumps(sub))
    out = subprocess.run([*CLI, "score", str(path), "--episodes", str(_split(world))],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "needs --world" in out.stderr and "sub.json" in out.stderr
