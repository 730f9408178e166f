"""R2R-CE (VLN-CE): episodes, oracle, vocabulary and embeddings; errors and round trips."""

from __future__ import annotations

import copy
import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlnkit.datasets import (
    Episode,
    Vocabulary,
    heading_from_rotation,
    read_embeddings,
    read_r2r,
    read_r2r_ce,
    read_r2r_ce_gt,
    read_vocab,
    write_embeddings,
    write_r2r_ce,
    write_r2r_ce_gt,
)
from vlnkit.errors import ConfigError, DataFormatError

CE = "r2r_ce/R2R_VLNCE_v1-3_preprocessed"
WORDS = ["<pad>", "<unk>", "go", "left", "stop"]


def yaw(theta: float) -> list[float]:
    """Habitat quaternion (x, y, z, w) turning ``theta`` counter-clockwise about +y."""
    return [0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)]


def vocab_json(words: list[str] = WORDS) -> dict[str, Any]:
    stoi = {w: i for i, w in enumerate(words)}
    return {"word_list": words, "word2idx_dict": stoi, "stoi": stoi, "itos": words,
            "num_vocab": len(words), "UNK_INDEX": 1, "PAD_INDEX": 0}


def episode_record(episode_id: int = 1) -> dict[str, Any]:
    return {
        "episode_id": episode_id, "trajectory_id": 37, "scene_id": "mp3d/scanA/scanA.glb",
        "start_position": [1.0, 0.5, -2.0], "start_rotation": yaw(math.pi / 2),
        "info": {"geodesic_distance": 6.5},
        "goals": [{"position": [4.0, 0.5, -6.0], "radius": 3.0}],
        "instruction": {"instruction_text": "Go left and stop. ", "instruction_tokens": [2, 3, 4, 0, 0]},
        "reference_path": [[1.0, 0.5, -2.0], [4.0, 0.5, -6.0]],
    }


def gt_json() -> dict[str, Any]:
    return {"1": {"locations": [[1.0, 0.5, -2.0], [1.25, 0.5, -2.0]], "actions": [1, 0], "forward_steps": 1},
            "2": {"locations": [[0.0, 0.0, 0.0]], "actions": [0], "forward_steps": 0}}


def read_gz(path: Path) -> Any:
    return json.loads(gzip.decompress(path.read_bytes()))


def write_gz(path: Path, data: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    return path


@pytest.fixture()
def ce_file(tmp_path: Path) -> Path:
    data = {"episodes": [episode_record(1), episode_record(2)], "instruction_vocab": vocab_json()}
    return write_gz(tmp_path / "toy" / "toy.json.gz", data)


def test_episode_fields(ce_file: Path) -> None:
    first, second = read_r2r_ce(ce_file)
    assert (first.instr_id, second.instr_id) == ("1", "2")
    assert (first.scan, first.path, first.goal, first.path_id) == ("scanA", (), None, 37)
    assert first.instruction == "Go left and stop. "
    assert first.heading == pytest.approx(3 * math.pi / 2)  # a left turn of 90 deg: MatterSim 270 deg
    info = first.continuous
    assert info is not None
    assert info.start_position == (1.0, 0.5, -2.0) and info.goal_position == (4.0, 0.5, -6.0)
    assert info.goal_radius == 3.0 and info.geodesic_distance == 6.5
    assert info.instruction_tokens == (2, 3, 4, 0, 0)
    assert info.reference_path == ((1.0, 0.5, -2.0), (4.0, 0.5, -6.0))
    assert info.gt_actions is None


def test_start_of_a_continuous_episode_is_a_named_error(ce_file: Path) -> None:
    episode = read_r2r_ce(ce_file)[0]
    with pytest.raises(DataFormatError, match="no viewpoint path") as info:
        _ = episode.start
    assert (info.value.record, info.value.field) == ("1", "path")


@pytest.mark.parametrize(
    ("rotation", "heading"),
    [([0.0, 0.0, 0.0, 1.0], 0.0), (yaw(-math.pi / 2), math.pi / 2), (yaw(math.pi), math.pi),
     (yaw(-math.pi / 6), math.pi / 6),
     ([-0.0, 0.9659258262890683, -0.0, -0.25881904510252063], 5 * math.pi / 6)],  # val_seen episode 1
)
def test_heading_from_rotation(rotation: list[float], heading: float) -> None:
    assert heading_from_rotation(tuple(rotation)) == pytest.approx(heading)


def test_ground_truth(ce_file: Path, tmp_path: Path) -> None:
    gt_path = write_gz(tmp_path / "toy" / "toy_gt.json.gz", gt_json())
    first, second = read_r2r_ce(ce_file, gt_path)
    assert first.continuous is not None and second.continuous is not None
    assert first.continuous.gt_locations == ((1.0, 0.5, -2.0), (1.25, 0.5, -2.0))
    assert first.continuous.gt_actions == (1, 0) and first.continuous.gt_forward_steps == 1
    assert second.continuous.gt_forward_steps == 0


def test_ground_truth_missing_an_episode(ce_file: Path, tmp_path: Path) -> None:
    gt = gt_json()
    del gt["2"]
    gt_path = write_gz(tmp_path / "toy_gt.json.gz", gt)
    with pytest.raises(DataFormatError, match="no ground truth") as info:
        read_r2r_ce(ce_file, gt_path)
    assert (info.value.path, info.value.record) == (str(gt_path), "2")


@pytest.mark.parametrize(
    ("key", "field", "value"),
    [("1", "forward_steps", "1"), ("1", "actions", [1, "stop"]), ("1", "locations", [[0.0, 0.0]]),
     ("2", "locations", None)],
)
def test_bad_ground_truth(tmp_path: Path, key: str, field: str, value: Any) -> None:
    gt = gt_json()
    if value is None:
        del gt[key][field]
    else:
        gt[key][field] = value
    path = write_gz(tmp_path / "x_gt.json.gz", gt)
    with pytest.raises(DataFormatError) as info:
        read_r2r_ce_gt(path)
    assert (info.value.path, info.value.record, info.value.field) == (str(path), key, field)


def test_round_trip(ce_file: Path, tmp_path: Path) -> None:
    gt_path = write_gz(tmp_path / "toy_gt.json.gz", gt_json())
    episodes = read_r2r_ce(ce_file, gt_path)
    vocab = read_vocab(ce_file)
    out, gt_out = tmp_path / "out" / "toy.json.gz", tmp_path / "out" / "toy_gt.json.gz"
    write_r2r_ce(out, episodes, vocab)
    write_r2r_ce_gt(gt_out, episodes)
    assert json.loads(gzip.decompress(out.read_bytes())) == json.loads(gzip.decompress(ce_file.read_bytes()))
    assert json.loads(gzip.decompress(gt_out.read_bytes())) == gt_json()
    assert read_r2r_ce(out, gt_out) == episodes
    first = out.read_bytes()
    write_r2r_ce(out, episodes, vocab)
    assert out.read_bytes() == first  # deterministic gzip


def test_writer_refuses(ce_file: Path, tmp_path: Path) -> None:
    import dataclasses

    episode = read_r2r_ce(ce_file)[0]
    vocab = read_vocab(ce_file)
    plain = Episode(instr_id="1_0", scan="s", instruction="go", heading=0.0, path=("a",), goal=None)
    for bad, field in [(plain, "continuous"), (dataclasses.replace(episode, instr_id="9"), "instr_id")]:
        with pytest.raises(DataFormatError) as info:
            write_r2r_ce(tmp_path / "o.json.gz", [bad], vocab)
        assert info.value.field == field
    with pytest.raises(DataFormatError, match="no ground truth"):
        write_r2r_ce_gt(tmp_path / "o_gt.json.gz", [episode])


MISSING = object()


@pytest.mark.parametrize(
    ("field", "value", "reported"),
    [
        ("episode_id", MISSING, "episode_id"), ("episode_id", "1", "episode_id"),
        ("trajectory_id", MISSING, "trajectory_id"),
        ("scene_id", "mp3d/scanA", "scene_id"), ("scene_id", 3, "scene_id"),
        ("start_position", [1.0, 2.0], "start_position"),
        ("start_position", [1.0, "2", 3.0], "start_position"),
        ("start_rotation", [0.0, 0.5, 0.0, 0.5], "start_rotation"),
        ("start_rotation", MISSING, "start_rotation"),
        ("goals", [], "goals"), ("goals", [{"position": [0, 0, 0], "radius": 3}] * 2, "goals"),
        ("goals", [{"position": [0, 0, 0]}], "goals[0].radius"),
        ("goals", [{"position": [0, 0], "radius": 3}], "goals[0].position"),
        ("goals", ["here"], "goals"),
        ("info", {"geodesic_distance": "far"}, "info.geodesic_distance"), ("info", [], "info"),
        ("instruction", MISSING, "instruction"), ("instruction", "go", "instruction"),
        ("instruction", {"instruction_tokens": []}, "instruction.instruction_text"),
        ("instruction", {"instruction_text": " ", "instruction_tokens": []}, "instruction.instruction_text"),
        ("instruction", {"instruction_text": "go", "instruction_tokens": [1.5]},
         "instruction.instruction_tokens"),
        ("instruction", {"instruction_text": "go"}, "instruction.instruction_tokens"),
        ("reference_path", [], "reference_path"), ("reference_path", [[0, 0, 0], [1, 1]], "reference_path"),
    ],
)
def test_bad_episode_fields(tmp_path: Path, field: str, value: Any, reported: str) -> None:
    bad = episode_record(2)
    if value is MISSING:
        del bad[field]
    else:
        bad[field] = copy.deepcopy(value)
    path = write_gz(tmp_path / "bad.json.gz", {"episodes": [episode_record(1), bad]})
    with pytest.raises(DataFormatError) as info:
        read_r2r_ce(path)
    assert (info.value.path, info.value.record, info.value.field) == (str(path), 1, reported)


def test_info_is_optional(tmp_path: Path) -> None:
    record = episode_record()
    del record["info"]
    (episode,) = read_r2r_ce(write_gz(tmp_path / "x.json.gz", {"episodes": [record]}))
    assert episode.continuous is not None and episode.continuous.geodesic_distance is None


@pytest.mark.parametrize("data", [[episode_record()], {"episode": []}, {"episodes": {"1": {}}}])
def test_bad_top_level(tmp_path: Path, data: Any) -> None:
    path = write_gz(tmp_path / "x.json.gz", data)
    with pytest.raises(DataFormatError) as info:
        read_r2r_ce(path)
    assert info.value.path == str(path) and info.value.record is None


def test_duplicate_episode_id(tmp_path: Path) -> None:
    path = write_gz(tmp_path / "x.json.gz", {"episodes": [episode_record(1), episode_record(1)]})
    with pytest.raises(DataFormatError, match="duplicate episode_id") as info:
        read_r2r_ce(path)
    assert info.value.record == 1


def test_truncated_gzip(ce_file: Path, tmp_path: Path) -> None:
    path = tmp_path / "cut.json.gz"
    path.write_bytes(ce_file.read_bytes()[:-20])
    with pytest.raises(DataFormatError, match="gzip") as info:
        read_r2r_ce(path)
    assert info.value.path == str(path)


# --- vocabulary ------------------------------------------------------------------------------

def test_vocabulary(ce_file: Path) -> None:
    vocab = read_vocab(ce_file)
    assert vocab == Vocabulary(tuple(WORDS), pad_index=0, unk_index=1)
    assert len(vocab) == 5 and vocab.stoi["left"] == 3
    assert vocab.index("stop") == 4 and vocab.index("zebra") == 1
    assert vocab.to_json() == vocab_json()


@pytest.mark.parametrize(
    ("changes", "field"),
    [({"word_list": ["<pad>", "<unk>", "go", "go"]}, None), ({"PAD_INDEX": 9}, None),
     ({"word_list": []}, "word_list"), ({"UNK_INDEX": "1"}, "UNK_INDEX"),
     ({"stoi": {"go": 0}}, "stoi"), ({"itos": ["x"]}, "itos"), ({"num_vocab": 3}, "num_vocab")],
)
def test_bad_vocabulary(tmp_path: Path, changes: dict[str, Any], field: str | None) -> None:
    raw = dict(vocab_json(), **changes)
    path = write_gz(tmp_path / "v.json.gz", {"episodes": [], "instruction_vocab": raw})
    with pytest.raises(DataFormatError) as info:
        read_vocab(path)
    assert (info.value.path, info.value.record, info.value.field) == (str(path), "instruction_vocab", field)


def test_vocabulary_missing(tmp_path: Path) -> None:
    path = write_gz(tmp_path / "v.json.gz", {"episodes": []})
    with pytest.raises(DataFormatError, match="missing field") as info:
        read_vocab(path)
    assert info.value.field == "instruction_vocab"


def test_vocabulary_constructor_validates() -> None:
    with pytest.raises(ConfigError, match="unk_index"):
        Vocabulary(("<pad>",), unk_index=1)


# --- embeddings ------------------------------------------------------------------------------

def test_embeddings_round_trip(tmp_path: Path) -> None:
    rows = [[0.0, 0.0, 0.0], [0.5, -1.25, 2.0]]
    path = write_gz(tmp_path / "embeddings.json.gz", rows)
    array = read_embeddings(path, vocab_size=2, dim=3)
    assert array.dtype == np.float32 and array.shape == (2, 3)
    out = tmp_path / "out.json.gz"
    write_embeddings(out, array)
    assert json.loads(gzip.decompress(out.read_bytes())) == rows
    with pytest.raises(ConfigError):
        write_embeddings(out, array[0])


@pytest.mark.parametrize(
    ("rows", "kwargs", "record"),
    [([[0.0, 1.0], [1.0]], {}, 1), ([[0.0, 1.0], [1.0, "x"]], {}, 1), ([[0.0, 1.0], [1.0, True]], {}, 1),
     ([[0.0, 1.0], 7], {}, 1), ([[0.0, 1.0]], {"dim": 3}, 0), ([[0.0, 1.0]], {"vocab_size": 2}, None),
     ([], {}, None), ({"a": [1.0]}, {}, None), ([[]], {}, 0)],
)
def test_bad_embeddings(tmp_path: Path, rows: Any, kwargs: dict[str, int], record: int | None) -> None:
    path = write_gz(tmp_path / "embeddings.json.gz", rows)
    with pytest.raises(DataFormatError) as info:
        read_embeddings(path, **kwargs)
    assert (info.value.path, info.value.record) == (str(path), record)


# --- real data ------------------------------------------------------------------------------

@pytest.mark.realdata
@pytest.mark.parametrize(("split", "count"), [("train", 10819), ("val_seen", 778)])
def test_real_counts(data_root: Path, split: str, count: int) -> None:
    episodes = read_r2r_ce(data_root / CE / split / f"{split}.json.gz")
    assert len(episodes) == count
    assert all(e.continuous is not None and len(e.continuous.instruction_tokens) == 200 for e in episodes)


@pytest.mark.realdata
def test_real_val_seen_with_ground_truth(data_root: Path) -> None:
    folder = data_root / CE / "val_seen"
    episodes = read_r2r_ce(folder / "val_seen.json.gz", folder / "val_seen_gt.json.gz")
    first = episodes[0]
    assert (first.instr_id, first.scan, first.path_id) == ("1", "s8pcmisQ38h", 37)
    for e in episodes:
        info = e.continuous
        assert info is not None and info.gt_actions is not None and info.gt_locations is not None
        assert info.gt_actions[-1] == 0 and info.gt_forward_steps == info.gt_actions.count(1)


@pytest.mark.realdata
def test_real_heading_and_text_match_r2r(data_root: Path) -> None:
    # VLN-CE snaps R2R's start heading to 30 degree steps: within 15 degrees, same instruction.
    r2r = {e.path_id: e for e in read_r2r(data_root / "r2r" / "R2R_val_seen.json")}
    texts: dict[int | None, set[str]] = {}
    for e in read_r2r(data_root / "r2r" / "R2R_val_seen.json"):
        texts.setdefault(e.path_id, set()).add(e.instruction)
    for e in read_r2r_ce(data_root / CE / "val_seen" / "val_seen.json.gz"):
        reference = r2r[e.path_id]
        gap = (e.heading - reference.heading + math.pi) % (2 * math.pi) - math.pi
        assert abs(gap) <= math.radians(15) + 1e-6 and e.scan == reference.scan
        assert e.instruction in texts[e.path_id]


@pytest.mark.realdata
def test_real_vocab_and_embeddings(data_root: Path) -> None:
    vocab = read_vocab(data_root / CE / "val_seen" / "val_seen.json.gz")
    assert len(vocab) == 2504 and (vocab.pad_index, vocab.unk_index) == (0, 1)
    assert vocab == read_vocab(data_root / CE / "train" / "train.json.gz")
    embeddings = read_embeddings(data_root / CE / "embeddings.json.gz", vocab_size=len(vocab), dim=50)
    assert embeddings.shape == (2504, 50) and embeddings.dtype == np.float32
    assert not embeddings[vocab.pad_index].any()


@pytest.mark.realdata
def test_real_round_trip_equals_original(data_root: Path, tmp_path: Path) -> None:
    folder = data_root / CE / "val_seen"
    source, gt_source = folder / "val_seen.json.gz", folder / "val_seen_gt.json.gz"
    episodes = read_r2r_ce(source, gt_source)
    out, gt_out = tmp_path / "val_seen.json.gz", tmp_path / "val_seen_gt.json.gz"
    write_r2r_ce(out, episodes, read_vocab(source))
    write_r2r_ce_gt(gt_out, episodes)
    for mine, theirs in [(out, source), (gt_out, gt_source)]:
        assert read_gz(mine) == read_gz(theirs)


@pytest.mark.realdata
def test_real_embeddings_round_trip(data_root: Path, tmp_path: Path) -> None:
    source = data_root / CE / "embeddings.json.gz"
    out = tmp_path / "embeddings.json.gz"
    write_embeddings(out, read_embeddings(source))
    assert read_gz(out) == read_gz(source)
