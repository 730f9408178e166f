"""Fixtures of the training tests: a 3 x 3 grid scan, its 72 episodes, a tiny policy and config."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from vlnkit.datasets.episode import Episode
from vlnkit.scenes import Scenes
from vlnkit.training.checkpoint import seed_everything
from vlnkit.training.config import TrainConfig
from vlnkit.training.testing import TinyPolicy, grid_episodes, grid_scenes

TINY = {"iterations": 6, "batch_size": 8, "lr": 1e-2, "checkpoint_every": 2, "progress_bar": False,
        "tensorboard": False}


@pytest.fixture
def grid(tmp_path: Path) -> Scenes:
    """The grid scan's connectivity in a fresh folder."""
    return grid_scenes(tmp_path / "connectivity")


@pytest.fixture
def episodes() -> list[Episode]:
    """All 72 (start, goal) pairs of the grid, shuffled."""
    return grid_episodes()


@pytest.fixture
def make_config() -> Callable[..., TrainConfig]:
    """A few-iteration config (no progress bar, no TensorBoard) with overrides."""
    def make(**overrides: Any) -> TrainConfig:
        return TrainConfig(**{**TINY, **overrides})

    return make


@pytest.fixture
def make_policy() -> Callable[[int], TinyPolicy]:
    """The tiny policy initialized under a seed."""
    def make(seed: int = 0) -> TinyPolicy:
        seed_everything(seed)
        return TinyPolicy()

    return make
