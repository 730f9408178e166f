"""Fixtures of the learned-model tests: a made-up 5-viewpoint world with random features, and
two small real scans (R2R val_seen episodes, REVERIE objects)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnkit.agents.encoders import ObjectFeatureObservation
from vlnkit.agents.text import Vocabulary
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.envs import InMemoryFeatureStore, ObjectObservation
from vlnkit.envs.features import feature_key
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity
from vlnkit.scenes.objects import ObjectAnnotations

REAL_SCANS = ("17DRP5sb8fy", "s8pcmisQ38h")  # small scans (48 and 50 viewpoints), 12 val_seen episodes
TOY_DIM = 16
# v0 in the middle; v1 2 m north, v3 2 m further north; v2 2 m east; v4 2 m west.
TOY_POSITIONS = np.array([[0, 0, 0], [0, 2, 0], [2, 0, 0], [0, 4, 0], [-2, 0, 0]], dtype=float)
TOY_EDGES = [(0, 1), (0, 2), (1, 3), (0, 4)]
TOY_VPS = [f"v{i}" for i in range(5)]
TOY_ROUTES = [("v0", "v1", "v3"), ("v2", "v0", "v1"), ("v4", "v0", "v2"), ("v3", "v1", "v0", "v4"),
              ("v1", "v0"), ("v2", "v0", "v4"), ("v4", "v0", "v1", "v3"), ("v3", "v1")]
TOY_TEXTS = ["walk north past the hall and stop at the door", "go west then turn right into the hall",
             "head east to the kitchen and wait", "walk south then go west to the sofa",
             "go south and stop", "walk west past the table", "head east then north to the door",
             "go south to the hall"]


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny models on a shared 2-core machine: one intra-op thread is ~100x faster than two."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@dataclass
class ToyWorld:
    """Scenes over the toy scan, its episodes and a random feature store."""

    scenes: Scenes
    episodes: list[Episode]
    store: InMemoryFeatureStore


def _toy_scenes(directory: Path) -> Scenes:
    unobstructed = np.zeros((5, 5), dtype=bool)
    for i, j in TOY_EDGES:
        unobstructed[i, j] = unobstructed[j, i] = True
    write_connectivity(directory, "toy", connectivity_records(TOY_VPS, TOY_POSITIONS, unobstructed))
    return Scenes(directory, cache=False)


@pytest.fixture
def toy(tmp_path: Path) -> ToyWorld:
    rng = np.random.default_rng(0)
    pairs = enumerate(zip(TOY_ROUTES, TOY_TEXTS, strict=True))
    episodes = [Episode(instr_id=f"t{i}", scan="toy", instruction=text, heading=float(i), path=route,
                        goal=route[-1]) for i, (route, text) in pairs]
    store = InMemoryFeatureStore({feature_key("toy", vp): rng.standard_normal((36, TOY_DIM))
                                  for vp in TOY_VPS})
    return ToyWorld(_toy_scenes(tmp_path), episodes, store)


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
