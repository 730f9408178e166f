"""R2R reader and writer: made-up files for every error path and round trip, plus the real splits."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from vlnkit.datasets import Episode, read_r2r, write_r2r
from vlnkit.errors import DataFormatError

RECORDS: list[dict[str, Any]] = [
    {"distance": 4.5, "scan": "scanA", "path_id": 7, "path": ["a", "b", "c"], "heading": 1.5,
     "instructions": ["Walk to the kitchen. ", "Go past the sofa."]},
    {"distance": 2.0, "scan": "scanB", "path_id": 9, "path": ["x", "y"], "heading": 0,
     "instructions": ["Turn left.", "Stop at the door.", "Exit."]},
]


def write(tmp_path: Path, data: Any, name: str = "R2R_toy.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_one_episode_per_instruction(tmp_path: Path) -> None:
    episodes = read_r2r(write(tmp_path, RECORDS))
    assert [e.instr_id for e in episodes] == ["7_0", "7_1", "9_0", "9_1", "9_2"]
    first = episodes[0]
    assert first == Episode(instr_id="7_0", scan="scanA", instruction="Walk to the kitchen. ", heading=1.5,
                            path=("a", "b", "c"), goal="c", path_id=7, instr_index=0, distance=4.5)
    assert first.start == "a"
    assert episodes[4].instr_index == 2 and isinstance(episodes[4].heading, float)


def test_test_split_has_no_goal(tmp_path: Path) -> None:
    record = {"scan": "s", "path_id": 3, "path": ["a"], "heading": 0.1, "instructions": ["go"]}
    (episode,) = read_r2r(write(tmp_path, [record]))
    assert episode.goal is None and episode.distance is None and episode.start == "a"


def test_goal_kept_without_distance_when_path_is_longer(tmp_path: Path) -> None:
    record = {"scan": "s", "path_id": 3, "path": ["a", "b"], "heading": 0.1, "instructions": ["go"]}
    assert read_r2r(write(tmp_path, [record]))[0].goal == "b"


def test_round_trip(tmp_path: Path) -> None:
    source = write(tmp_path, RECORDS)
    episodes = read_r2r(source)
    out = tmp_path / "out" / "R2R_copy.json"
    write_r2r(out, episodes)
    assert read_r2r(out) == episodes
    assert json.loads(out.read_text()) == RECORDS
    assert list(json.loads(out.read_text())[0]) == list(RECORDS[0])  # key order kept


def test_writer_regroups_shuffled_episodes(tmp_path: Path) -> None:
    episodes = read_r2r(write(tmp_path, RECORDS))
    out = tmp_path / "R2R_out.json"
    write_r2r(out, [episodes[3], episodes[0], episodes[4], episodes[2], episodes[1]])
    assert {r["path_id"]: r for r in json.loads(out.read_text())} == {r["path_id"]: r for r in RECORDS}


MISSING = object()


def _bad(field: str, value: Any) -> list[dict[str, Any]]:
    records = copy.deepcopy(RECORDS)
    if value is MISSING:
        del records[1][field]
    else:
        records[1][field] = value
    return records


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("scan", MISSING), ("scan", 5), ("scan", ""),
        ("path_id", MISSING), ("path_id", "9"), ("path_id", 9.5), ("path_id", True),
        ("path", MISSING), ("path", "x y"), ("path", []), ("path", ["x", 3]),
        ("heading", MISSING), ("heading", "0.5"), ("heading", True), ("heading", None),
        ("heading", float("nan")),
        ("instructions", MISSING), ("instructions", []), ("instructions", "go"),
        ("instructions", ["go", 3]), ("instructions", ["go", "  "]),
        ("distance", "far"), ("distance", float("inf")),
    ],
)
def test_bad_field_names_file_record_and_field(tmp_path: Path, field: str, value: Any) -> None:
    path = write(tmp_path, _bad(field, value))
    with pytest.raises(DataFormatError) as info:
        read_r2r(path)
    err = info.value
    assert (err.path, err.record, err.field) == (str(path), 1, field)
    assert str(path) in str(err) and "record 1" in str(err) and repr(field) in str(err)


def test_record_not_an_object(tmp_path: Path) -> None:
    path = write(tmp_path, [RECORDS[0], ["not", "a", "record"]])
    with pytest.raises(DataFormatError, match="record 1: expected an object"):
        read_r2r(path)


@pytest.mark.parametrize("data", [{"episodes": []}, "R2R", 3])
def test_top_level_not_a_list(tmp_path: Path, data: Any) -> None:
    path = write(tmp_path, data)
    with pytest.raises(DataFormatError, match="expected a list of records") as info:
        read_r2r(path)
    assert info.value.path == str(path)


def test_truncated_and_malformed_json(tmp_path: Path) -> None:
    text = json.dumps(RECORDS)
    for k, broken in enumerate([text[: len(text) // 2], text.replace(":", "=", 1), ""]):
        path = tmp_path / f"R2R_broken{k}.json"
        path.write_text(broken)
        with pytest.raises(DataFormatError, match="malformed JSON") as info:
            read_r2r(path)
        assert info.value.path == str(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError, match="file not found"):
        read_r2r(tmp_path / "R2R_nope.json")


def test_duplicate_path_id(tmp_path: Path) -> None:
    records = copy.deepcopy(RECORDS)
    records[1]["path_id"] = 7
    with pytest.raises(DataFormatError, match="duplicate path_id 7") as info:
        read_r2r(write(tmp_path, records))
    assert (info.value.record, info.value.field) == (1, "path_id")


@pytest.fixture()
def episodes(tmp_path: Path) -> list[Episode]:
    return read_r2r(write(tmp_path, RECORDS))


def _replace(episodes: list[Episode], k: int, **changes: Any) -> list[Episode]:
    import dataclasses

    out = list(episodes)
    out[k] = dataclasses.replace(out[k], **changes)
    return out


@pytest.mark.parametrize(
    ("k", "changes", "field"),
    [
        (1, {"path": ("a", "b")}, "path"),
        (1, {"scan": "other"}, "scan"),
        (1, {"heading": 0.0}, "heading"),
        (1, {"distance": 1.0}, "distance"),
        (1, {"instr_id": "7_5", "instr_index": 5}, "instr_index"),
        (1, {"instr_id": "seven"}, "instr_id"),
        (0, {"path_id": None}, "path_id"),
        (0, {"path": ()}, "path"),
    ],
)
def test_writer_refuses_inconsistent_episodes(
    tmp_path: Path, episodes: list[Episode], k: int, changes: dict[str, Any], field: str
) -> None:
    out = tmp_path / "R2R_out.json"
    with pytest.raises(DataFormatError) as info:
        write_r2r(out, _replace(episodes, k, **changes))
    assert (info.value.path, info.value.field) == (str(out), field)
    assert not out.exists()


# --- real data ------------------------------------------------------------------------------

@pytest.mark.realdata
@pytest.mark.parametrize(("split", "count"), [("train", 14039), ("val_seen", 1021), ("test", 4173)])
def test_real_counts(data_root: Path, split: str, count: int) -> None:
    episodes = read_r2r(data_root / "r2r" / f"R2R_{split}.json")
    assert len(episodes) == count
    assert len({e.instr_id for e in episodes}) == count
    if split == "test":
        assert all(e.goal is None and len(e.path) == 1 and e.distance is None for e in episodes)
    else:
        assert all(e.goal == e.path[-1] and e.distance is not None for e in episodes)


@pytest.mark.realdata
def test_real_val_seen_first_episode(data_root: Path) -> None:
    first = read_r2r(data_root / "r2r" / "R2R_val_seen.json")[0]
    assert (first.instr_id, first.scan) == ("5593_0", "vyrNrziPKCB")
    assert (first.heading, first.distance) == (0.053, 7.27)
    assert first.start == "c8a5472a5ef243319ffa4f88d3ddb4bd"
    assert first.goal == "bf12f8713f7d44a9b2d4dee1c8d43ba7"


@pytest.mark.realdata
@pytest.mark.parametrize("split", ["val_seen", "test", "train"])
def test_real_round_trip_equals_original(data_root: Path, tmp_path: Path, split: str) -> None:
    source = data_root / "r2r" / f"R2R_{split}.json"
    episodes = read_r2r(source)
    out = tmp_path / f"R2R_{split}.json"
    write_r2r(out, episodes)
    assert json.loads(out.read_text()) == json.loads(source.read_text())
    assert read_r2r(out) == episodes
