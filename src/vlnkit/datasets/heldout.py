"""The held-out training scans: an unseen split made from R2R train, shared by every experiment.

R2R's val_unseen/test scans are the usual unseen sets; experiments that want a second unseen set
without touching them hold a few *training* scans out of training instead. One list, so the seed
systems' ``heldout_train_scans`` rows are comparable with each other.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

# Seven of R2R's 61 train scans: every 10th in sorted order (571 paths, 1,714 instructions).
HELDOUT_TRAIN_SCANS: tuple[str, ...] = ("17DRP5sb8fy", "8WUmhLawc2A", "JmbYfDe2QKZ", "VLzqgDo317F",
                                        "cV4RVeZvu5T", "pRbA3pwrgk9", "vyrNrziPKCB")

T = TypeVar("T")


@dataclass(frozen=True)
class HeldoutSplits(Generic[T]):
    """``train`` minus the held-out scans, ``val_seen`` minus them (so it stays seen), and ``heldout``."""

    train: list[T]
    val_seen: list[T]
    heldout: list[T]


def split_heldout(train: Iterable[T], val_seen: Iterable[T], scan_of: Callable[[T], str] | None = None,
                  scans: Sequence[str] = HELDOUT_TRAIN_SCANS) -> HeldoutSplits[T]:
    """Split R2R train and val_seen records (dicts or :class:`Episode`) by the held-out scans."""
    held = set(scans)
    get = scan_of or _scan
    train_kept: list[T] = []
    heldout: list[T] = []
    for record in train:
        (heldout if get(record) in held else train_kept).append(record)
    seen = [r for r in val_seen if get(r) not in held]
    return HeldoutSplits(train_kept, seen, heldout)


def _scan(record: Any) -> str:
    return str(record["scan"] if isinstance(record, dict) else record.scan)


def write_heldout_files(r2r_dir: Path, folder: Path) -> dict[str, Path]:
    """Split R2R train and val_seen (``R2R_*.json`` in ``r2r_dir``); write the three R2R files.

    Returns ``{"train", "val_seen", "heldout_train_scans"} -> path`` under ``folder``.
    """
    from vlnkit.io import write_json

    split = split_heldout(json.loads((r2r_dir / "R2R_train.json").read_text()),
                          json.loads((r2r_dir / "R2R_val_seen.json").read_text()))
    folder.mkdir(parents=True, exist_ok=True)
    files = {"train": folder / "R2R_train_minus_heldout.json",
             "val_seen": folder / "R2R_val_seen_minus_heldout.json",
             "heldout_train_scans": folder / "R2R_heldout.json"}
    for key, records in (("train", split.train), ("val_seen", split.val_seen),
                         ("heldout_train_scans", split.heldout)):
        write_json(files[key], records)
    return files
