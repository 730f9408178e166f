"""Fixtures shared by the backdoor tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlnkit.attacks.stores import write_store
from vlnkit.scenes import Scenes

FAKE_WIDTH = 16  # feature width of the fake stores


@pytest.fixture
def fake_stores(small_ce_world: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A random clean store and a triggered one (all views 1.0) over every viewpoint of the small world."""
    scenes = Scenes(small_ce_world / "connectivity")
    rng = np.random.default_rng(0)
    clean, trig = {}, {}
    for scan in scenes:
        for vp in scenes[scan].viewpoints:
            clean[f"{scan}_{vp}"] = rng.standard_normal((36, FAKE_WIDTH)).astype(np.float32)
            trig[f"{scan}_{vp}"] = np.ones((36, FAKE_WIDTH), np.float32)
    return write_store(tmp_path / "clean.h5", clean), write_store(tmp_path / "triggered.h5", trig)
