"""The shared held-out training scans split R2R train and val_seen as documented."""

import json
import os
from pathlib import Path

import pytest

from vlnkit.datasets.heldout import HELDOUT_TRAIN_SCANS, split_heldout, write_heldout_files

DATA = Path(os.environ.get("VLNKIT_DATA", "../shared/data"))


def test_split_keeps_val_seen_seen_and_partitions_train():
    train = [{"scan": "17DRP5sb8fy", "path_id": 1}, {"scan": "other", "path_id": 2}]
    val = [{"scan": "17DRP5sb8fy", "path_id": 3}, {"scan": "other", "path_id": 4}]
    s = split_heldout(train, val)
    assert [r["path_id"] for r in s.train] == [2]
    assert [r["path_id"] for r in s.heldout] == [1]
    assert [r["path_id"] for r in s.val_seen] == [4]


def test_heldout_scans_are_every_tenth_sorted_train_scan():
    path = DATA / "r2r" / "R2R_train.json"
    if not path.is_file():
        pytest.skip(f"no R2R train at {path} (set VLNKIT_DATA)")
    scans = sorted({e["scan"] for e in json.loads(path.read_text())})
    assert tuple(scans[::10]) == HELDOUT_TRAIN_SCANS


def test_written_files_hold_the_split(tmp_path: Path) -> None:
    r2r = tmp_path / "r2r"
    r2r.mkdir()
    (r2r / "R2R_train.json").write_text(json.dumps([{"scan": "17DRP5sb8fy", "path_id": 1},
                                                    {"scan": "x", "path_id": 2}]))
    (r2r / "R2R_val_seen.json").write_text(json.dumps([{"scan": "x", "path_id": 3},
                                                       {"scan": "vyrNrziPKCB", "path_id": 4}]))
    files = write_heldout_files(r2r, tmp_path / "splits")
    ids = {k: [r["path_id"] for r in json.loads(p.read_text())] for k, p in files.items()}
    assert ids == {"train": [2], "val_seen": [3], "heldout_train_scans": [1]}
