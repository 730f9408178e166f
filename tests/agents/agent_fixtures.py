"""The toy world of the learned-model tests (a made-up 5-viewpoint scan) and the two small real scans.

Imported by the tests as ``from agent_fixtures import ...``: a module named ``conftest`` would clash
with tests/training's when both folders run in one pytest invocation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vlnkit.datasets.episode import Episode
from vlnkit.envs import InMemoryFeatureStore
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity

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


@dataclass
class ToyWorld:
    """Scenes over the toy scan, its episodes and a random feature store."""

    scenes: Scenes
    episodes: list[Episode]
    store: InMemoryFeatureStore


def toy_scenes(directory: Path) -> Scenes:
    """Scenes over the toy scan, written as a connectivity file under ``directory``."""
    unobstructed = np.zeros((5, 5), dtype=bool)
    for i, j in TOY_EDGES:
        unobstructed[i, j] = unobstructed[j, i] = True
    write_connectivity(directory, "toy", connectivity_records(TOY_VPS, TOY_POSITIONS, unobstructed))
    return Scenes(directory, cache=False)
