"""Bad submissions give one clear error naming the file and the record."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vlnkit.datasets.episode import Episode
from vlnkit.datasets.submission import read_submission
from vlnkit.errors import (
    DataFormatError,
    SubmissionError,
    TrajectoryError,
    UnknownScanError,
    UnknownViewpointError,
)
from vlnkit.evaluation import score_submission
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity


@pytest.fixture()
def toy(tmp_path: Path) -> tuple[Scenes, list[Episode]]:
    # a - b - c in a line, 2 m apart; d is excluded.
    pos = np.array([[0, 0, 1.5], [0, 2, 1.5], [0, 4, 1.5], [0, 6, 1.5]], dtype=float)
    unob = np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0]], dtype=bool)
    inc = np.array([True, True, True, False])
    write_connectivity(tmp_path / "conn", "toy", connectivity_records(list("abcd"), pos, unob, included=inc))
    eps = [
        Episode(instr_id=f"1_{k}", scan="toy", instruction="go", heading=0.0, path=("a", "b", "c"),
                goal="c", path_id=1, instr_index=k)
        for k in range(2)
    ]
    return Scenes(tmp_path / "conn", cache=False), eps


def _write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "sub.json"
    path.write_text(json.dumps(data))
    return path


def _sub(*trajs: list[str]) -> list[dict]:
    return [{"instr_id": f"1_{k}", "trajectory": [[v, 0.0, 0.0] for v in t]} for k, t in enumerate(trajs)]


def test_good_submission_scores(toy, tmp_path: Path) -> None:
    scenes, eps = toy
    sub = read_submission(_write(tmp_path, _sub(["a", "b", "c"], ["a", "a"])))
    scores, summary = score_submission(sub, eps, scenes)
    assert summary["sr"] == 0.5 and scores[0].tl == 4.0 and scores[1].ne == 4.0 and scores[1].steps == 1


def test_jump_names_both_viewpoints(toy, tmp_path: Path) -> None:
    scenes, eps = toy
    path = _write(tmp_path, _sub(["a", "c"], ["a"]))
    with pytest.raises(TrajectoryError, match=r"sub.json: instr_id '1_0'.* from a to c"):
        score_submission(read_submission(path), eps, scenes, source=str(path))


def test_unknown_and_excluded_viewpoints(toy, tmp_path: Path) -> None:
    scenes, eps = toy
    for bad, why in (("zzz", "is not in"), ("d", "is not an included")):
        path = _write(tmp_path, _sub(["a", "b", "c", bad], ["a"]))
        with pytest.raises(UnknownViewpointError, match=f"entry 3: '{bad}' {why}"):
            score_submission(read_submission(path), eps, scenes, source=str(path))


def test_wrong_start(toy, tmp_path: Path) -> None:
    scenes, eps = toy
    with pytest.raises(TrajectoryError, match="starts at b"):
        score_submission(read_submission(_write(tmp_path, _sub(["b"], ["a"]))), eps, scenes)


def test_missing_and_unknown_ids(toy, tmp_path: Path) -> None:
    scenes, eps = toy
    with pytest.raises(SubmissionError, match=r"not provided for 1 instruction id\(s\): 1_1"):
        score_submission(read_submission(_write(tmp_path, _sub(["a"]))), eps, scenes)
    extra = [*_sub(["a"], ["a"]), {"instr_id": "9_0", "trajectory": [["a", 0, 0]]}]
    with pytest.raises(SubmissionError, match="not in the episodes: 9_0"):
        score_submission(read_submission(_write(tmp_path, extra)), eps, scenes)


def test_duplicate_id_names_both_records(tmp_path: Path) -> None:
    data = [*_sub(["a"]), *_sub(["a"])]
    with pytest.raises(SubmissionError, match=r"sub.json: record 1: field 'instr_id': .*first at record 0"):
        read_submission(_write(tmp_path, data))


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"instr_id": "1_0"}, "expected a list of results"),
        ([{"trajectory": [["a", 0, 0]]}], r"record 0: field 'instr_id': missing field"),
        ([{"instr_id": "1_0", "trajectory": []}], r"record 0: field 'trajectory': empty"),
        ([{"instr_id": "1_0", "trajectory": [[3, 0, 0]]}], r"record 0: field 'trajectory': entry 0"),
        ([{"instr_id": "1_0", "trajectory": "abc"}], r"field 'trajectory': expected a list"),
    ],
)
def test_malformed_submissions(tmp_path: Path, data: object, match: str) -> None:
    with pytest.raises(DataFormatError, match=match):
        read_submission(_write(tmp_path, data))


def test_truncated_json(tmp_path: Path) -> None:
    path = tmp_path / "sub.json"
    path.write_text(json.dumps(_sub(["a", "b"]))[:-7])
    with pytest.raises(DataFormatError, match=r"sub.json: malformed JSON at line 1"):
        read_submission(path)


def test_episode_in_an_unknown_scan_or_viewpoint(toy, tmp_path: Path) -> None:
    scenes, eps = toy
    sub = read_submission(_write(tmp_path, _sub(["a"], ["a"])))
    moved = [replace(eps[0], scan="elsewhere"), eps[1]]
    with pytest.raises(UnknownScanError, match="episode '1_0': scan 'elsewhere' has no connectivity"):
        score_submission(sub, moved, scenes)
    lost = [replace(eps[0], path=("a", "q"), goal="q"), eps[1]]
    with pytest.raises(UnknownViewpointError, match="episode '1_0': viewpoint 'q' is not in scan 'toy'"):
        score_submission(sub, lost, scenes)
