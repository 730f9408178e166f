"""The held-out training scans: an unseen split made from R2R train, shared by every experiment.

R2R's val_unseen/test scans are the usual unseen sets; experiments that want a second unseen set
without touching them hold a few *training* scans out of training instead. One list, so the seed
systems' ``heldout_train_scans`` rows are comparable with each other.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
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
