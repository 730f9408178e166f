"""Fine-Grained R2R: sub-instructions parsed safely, spans validated, round trips."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from vlnkit.datasets import read_fgr2r, read_r2r, write_fgr2r
from vlnkit.errors import DataFormatError

WORDS = [[["exit", "the", "room"], ["turn", "left"]], [["walk", "ahead"]]]
RECORD: dict[str, Any] = {
    "distance": 5.0, "scan": "scanA", "path_id": 11, "path": ["a", "b", "c", "d"], "heading": 0.25,
    "instructions": ["Exit the room, turn left.", "Walk ahead."],
    "new_instructions": str(WORDS),
    "chunk_view": [[[1, 2], [2, 4]], [[1, 4]]],
}


def write(tmp_path: Path, data: Any, name: str = "FGR2R_toy.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_sub_instructions_and_spans(tmp_path: Path) -> None:
    first, second = read_fgr2r(write(tmp_path, [RECORD]))
    assert first.instr_id == "11_0" and first.goal == "d"
    assert first.sub_instructions == ("exit the room", "turn left")
    assert first.chunk_view == ((1, 2), (2, 4))
    assert second.sub_instructions == ("walk ahead",) and second.chunk_view == ((1, 4),)


def test_fewer_entries_than_instructions_belong_to_the_first(tmp_path: Path) -> None:
    # As in the published FGR2R_val_seen.json, path 757 (4 instructions, 3 entries).
    record = copy.deepcopy(RECORD)
    record["instructions"].append("A third, unsplit instruction.")
    episodes = read_fgr2r(write(tmp_path, [record]))
    assert [len(e.sub_instructions) for e in episodes] == [2, 1, 0]
    assert episodes[2].chunk_view == ()
    out = tmp_path / "FGR2R_out.json"
    write_fgr2r(out, episodes)
    assert json.loads(out.read_text()) == [record]


def test_round_trip(tmp_path: Path) -> None:
    episodes = read_fgr2r(write(tmp_path, [RECORD]))
    out = tmp_path / "FGR2R_out.json"
    write_fgr2r(out, episodes)
    assert out.read_text() == json.dumps([RECORD])  # same bytes: same keys, order and repr
    assert read_fgr2r(out) == episodes


def test_never_evaluates_code(tmp_path: Path) -> None:
    record = dict(RECORD, new_instructions="__import__('os').system('touch HACKED')")
    with pytest.raises(DataFormatError, match="not a Python list literal") as info:
        read_fgr2r(write(tmp_path, [record]))
    assert (info.value.record, info.value.field) == (0, "new_instructions")
    assert not Path("HACKED").exists()


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("new_instructions", WORDS, "expected a string"),
        ("new_instructions", "[[['a', 'b']", "not a Python list literal"),
        ("new_instructions", "[1, 2]", "expected a list"),
        ("new_instructions", "[[['a', 3]]]", "expected a list"),
        ("new_instructions", "[[['a b']], [['c']]]", "contains a space"),
        ("new_instructions", str([WORDS[0]]), "1 sub-instruction entries, 2 chunk_view entries"),
        ("chunk_view", [[[1, 2], [2, 4]]], "2 sub-instruction entries, 1 chunk_view entries"),
        ("chunk_view", [[[1, 2]], [[1, 4]]], "instruction 0: 2 sub-instructions but 1 spans"),
        ("chunk_view", [[[0, 2], [2, 4]], [[1, 4]]], r"span \[0, 2\] not within 1..4"),
        ("chunk_view", [[[1, 2], [2, 5]], [[1, 4]]], r"span \[2, 5\] not within 1..4"),
        ("chunk_view", [[[3, 2], [2, 4]], [[1, 4]]], r"span \[3, 2\]"),
        ("chunk_view", [[[1, 2, 3], [2, 4]], [[1, 4]]], r"\[start, end\] integer pairs"),
        ("chunk_view", [[[1, "2"], [2, 4]], [[1, 4]]], r"\[start, end\] integer pairs"),
        ("chunk_view", "[[1, 2]]", "expected a list"),
        ("chunk_view", None, "missing field"),
        ("new_instructions", None, "missing field"),
    ],
)
def test_bad_fields(tmp_path: Path, field: str, value: Any, message: str) -> None:
    record = copy.deepcopy(RECORD)
    if value is None:
        del record[field]
    else:
        record[field] = value
    path = write(tmp_path, [RECORD, dict(record, path_id=12)])
    with pytest.raises(DataFormatError, match=message) as info:
        read_fgr2r(path)
    assert (info.value.path, info.value.record) == (str(path), 1)
    assert info.value.field in (field, "chunk_view")


def test_more_entries_than_instructions(tmp_path: Path) -> None:
    record = dict(RECORD, instructions=["only one"])
    with pytest.raises(DataFormatError, match="1 instructions"):
        read_fgr2r(write(tmp_path, [record]))


def test_r2r_fields_still_validated(tmp_path: Path) -> None:
    record = dict(RECORD, heading="north")
    with pytest.raises(DataFormatError) as info:
        read_fgr2r(write(tmp_path, [record]))
    assert info.value.field == "heading"


def test_writer_checks_span_count(tmp_path: Path) -> None:
    import dataclasses

    episodes = read_fgr2r(write(tmp_path, [RECORD]))
    episodes[0] = dataclasses.replace(episodes[0], chunk_view=((1, 4),))
    out = tmp_path / "FGR2R_out.json"
    with pytest.raises(DataFormatError, match="2 sub-instructions but 1 spans") as info:
        write_fgr2r(out, episodes)
    assert (info.value.record, info.value.field) == ("11_0", "chunk_view")


# --- real data ------------------------------------------------------------------------------

@pytest.mark.realdata
def test_real_val_seen(data_root: Path) -> None:
    episodes = read_fgr2r(data_root / "fgr2r" / "FGR2R_val_seen.json")
    r2r = read_r2r(data_root / "r2r" / "R2R_val_seen.json")
    assert len(episodes) == 1021
    assert [e.instr_id for e in episodes] == [e.instr_id for e in r2r]
    assert all(len(e.sub_instructions) == len(e.chunk_view) for e in episodes)
    assert sum(1 for e in episodes if not e.sub_instructions) == 1  # path 757's fourth instruction
    first = episodes[0]
    assert first.sub_instructions[0] == "exit the bedroom" and first.chunk_view[0] == (1, 3)


@pytest.mark.realdata
def test_real_round_trip_equals_original(data_root: Path, tmp_path: Path) -> None:
    source = data_root / "fgr2r" / "FGR2R_val_seen.json"
    episodes = read_fgr2r(source)
    out = tmp_path / "FGR2R_val_seen.json"
    write_fgr2r(out, episodes)
    assert json.loads(out.read_text()) == json.loads(source.read_text())
    assert read_fgr2r(out) == episodes
