"""REVERIE v2: instruction ids as in REVERIE's own loader, object ids, round trips."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from vlnkit.datasets import read_reverie, write_reverie
from vlnkit.errors import DataFormatError

RECORDS: list[dict[str, Any]] = [
    {"id": "1357_66", "path": ["a", "b", "c"], "objId": 66, "instructions": ["Clean the table", "Dust it"],
     "heading": 4.59, "scan": "scanA", "path_id": 1357},
    {"id": "1357_70", "path": ["a", "b", "c"], "objId": 70, "instructions": ["Open the fridge"],
     "heading": 4.59, "scan": "scanA", "path_id": 1357},
]


def write(tmp_path: Path, data: Any, name: str = "REVERIE_toy.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_episodes(tmp_path: Path) -> None:
    episodes = read_reverie(write(tmp_path, RECORDS))
    assert [e.instr_id for e in episodes] == ["1357_66_0", "1357_66_1", "1357_70_0"]
    assert [e.object_id for e in episodes] == ["66", "66", "70"]
    assert all(e.path_id == 1357 and e.goal == "c" and e.start == "a" for e in episodes)


def test_round_trip(tmp_path: Path) -> None:
    episodes = read_reverie(write(tmp_path, RECORDS))
    out = tmp_path / "REVERIE_out.json"
    write_reverie(out, episodes)
    assert out.read_text() == json.dumps(RECORDS)
    assert read_reverie(out) == episodes


def test_path_id_is_optional(tmp_path: Path) -> None:
    records = [{k: v for k, v in r.items() if k != "path_id"} for r in RECORDS]
    episodes = read_reverie(write(tmp_path, records))
    assert all(e.path_id is None for e in episodes)
    out = tmp_path / "REVERIE_out.json"
    write_reverie(out, episodes)
    assert json.loads(out.read_text()) == records


@pytest.mark.parametrize(
    ("field", "value"),
    [("id", None), ("id", 1357), ("id", ""), ("objId", None), ("objId", "66"), ("objId", 6.5),
     ("path", ["a", None]), ("heading", None), ("instructions", []), ("scan", None), ("path_id", "1357")],
)
def test_bad_fields(tmp_path: Path, field: str, value: Any) -> None:
    records = copy.deepcopy(RECORDS)
    if value is None:
        del records[1][field]
    else:
        records[1][field] = value
    path = write(tmp_path, records)
    with pytest.raises(DataFormatError) as info:
        read_reverie(path)
    assert (info.value.path, info.value.record, info.value.field) == (str(path), 1, field)


def test_duplicate_id(tmp_path: Path) -> None:
    records = copy.deepcopy(RECORDS)
    records[1]["id"] = "1357_66"
    with pytest.raises(DataFormatError, match="duplicate id '1357_66'") as info:
        read_reverie(write(tmp_path, records))
    assert (info.value.record, info.value.field) == (1, "id")


def test_top_level_not_a_list(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError, match="expected a list of records"):
        read_reverie(write(tmp_path, {"1357_66": RECORDS[0]}))


@pytest.mark.parametrize(
    ("changes", "field"),
    [({"object_id": "sofa"}, "object_id"), ({"object_id": None}, "object_id"),
     ({"instr_id": "1357_66_7"}, "instr_id"), ({"instr_id": "nounderscore"}, "instr_id"),
     ({"path": ()}, "path")],
)
def test_writer_refuses(tmp_path: Path, changes: dict[str, Any], field: str) -> None:
    episodes = read_reverie(write(tmp_path, RECORDS))
    episodes[0] = dataclasses.replace(episodes[0], **changes)
    out = tmp_path / "REVERIE_out.json"
    with pytest.raises(DataFormatError) as info:
        write_reverie(out, episodes)
    assert (info.value.path, info.value.field) == (str(out), field)


def test_writer_refuses_two_objects_for_one_id(tmp_path: Path) -> None:
    episodes = read_reverie(write(tmp_path, RECORDS))
    episodes[1] = dataclasses.replace(episodes[1], object_id="67")
    with pytest.raises(DataFormatError, match="differs") as info:
        write_reverie(tmp_path / "REVERIE_out.json", episodes)
    assert (info.value.record, info.value.field) == ("1357_66_1", "object_id")


# --- real data ------------------------------------------------------------------------------

@pytest.mark.realdata
@pytest.mark.parametrize(("split", "count"), [("train", 10290), ("val_seen", 1384)])
def test_real_counts(data_root: Path, split: str, count: int) -> None:
    episodes = read_reverie(data_root / "reverie" / f"REVERIE_{split}.json")
    assert len(episodes) == count
    assert len({e.instr_id for e in episodes}) == count
    assert all(e.instr_id.startswith(f"{e.path_id}_{e.object_id}_") for e in episodes)


@pytest.mark.realdata
def test_real_first_episode(data_root: Path) -> None:
    first = read_reverie(data_root / "reverie" / "REVERIE_val_seen.json")[0]
    assert (first.instr_id, first.object_id, first.scan, first.path_id) == (
        "1357_66_0", "66", "qoiz87JEwZ2", 1357)
    assert first.instruction == "Go to the entryway and clean the coffee table"
    assert first.goal == "267a7e2459054db7952fc1e3e45e98fa"


@pytest.mark.realdata
@pytest.mark.parametrize("split", ["train", "val_seen"])
def test_real_round_trip_equals_original(data_root: Path, tmp_path: Path, split: str) -> None:
    source = data_root / "reverie" / f"REVERIE_{split}.json"
    episodes = read_reverie(source)
    out = tmp_path / f"REVERIE_{split}.json"
    write_reverie(out, episodes)
    assert json.loads(out.read_text()) == json.loads(source.read_text())
