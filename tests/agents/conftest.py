"""Fixtures of the learned-model tests: a made-up 5-viewpoint world with random features, and
two small real scans (R2R val_seen episodes, REVERIE objects)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from agent_fixtures import REAL_SCANS, TOY_DIM, TOY_ROUTES, TOY_TEXTS, TOY_VPS, ToyWorld, toy_scenes

from vlnkit.agents.encoders import ObjectFeatureObservation
from vlnkit.agents.text import Vocabulary
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.envs import InMemoryFeatureStore, ObjectObservation
from vlnkit.envs.features import feature_key
from vlnkit.scenes.objects import ObjectAnnotations


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny models on a shared 2-core machine: one intra-op thread is ~100x faster than two."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def toy(tmp_path: Path) -> ToyWorld:
    rng = np.random.default_rng(0)
    pairs = enumerate(zip(TOY_ROUTES, TOY_TEXTS, strict=True))
    episodes = [Episode(instr_id=f"t{i}", scan="toy", instruction=text, heading=float(i), path=route,
                        goal=route[-1]) for i, (route, text) in pairs]
    store = InMemoryFeatureStore({feature_key("toy", vp): rng.standard_normal((36, TOY_DIM))
                                  for vp in TOY_VPS})
    return ToyWorld(toy_scenes(tmp_path), episodes, store)


@pytest.fixture
def toy_vocab(toy: ToyWorld) -> Vocabulary:
    return Vocabulary.build([e.instruction for e in toy.episodes], min_count=1)


@pytest.fixture(scope="session")
def real_episodes(data_root: Path) -> list[Episode]:
    episodes = load_episodes(data_root / "r2r" / "R2R_val_seen.json")
    return [e for e in episodes if e.scan in REAL_SCANS]


@pytest.fixture(scope="session")
def real_vocab(real_episodes: list[Episode]) -> Vocabulary:
    return Vocabulary.build([e.instruction for e in real_episodes], min_count=1)


@pytest.fixture(scope="session")
def real_objects(data_root: Path) -> ObjectObservation:
    return ObjectObservation(ObjectAnnotations(data_root / "reverie" / "BBox"))


@pytest.fixture(scope="session")
def real_object_features(real_objects: ObjectObservation) -> ObjectFeatureObservation:
    return ObjectFeatureObservation(real_objects)
