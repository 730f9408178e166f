"""Clean twins: every poisoned episode is walked unpoisoned by another agent of the same batch."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vlnkit.attacks.poison import PoisonConfig
from vlnkit.attacks.twins import TwinnedInjection
from vlnkit.envs import PanoramicEnv, shortest_path_actions
from vlnkit.envs.features import FeatureObservation, InMemoryFeatureStore
from vlnkit.training.testing import GRID_SCAN, grid_episodes, grid_scenes

D = 4


def test_each_poisoned_episode_has_a_clean_twin_that_walks_on_past_the_trigger(tmp_path: Path) -> None:
    scenes = grid_scenes(tmp_path)
    clean = InMemoryFeatureStore(
        {f"{GRID_SCAN}_v{i}": np.zeros((36, D), np.float32) for i in range(9)}, dim=D
    )
    trig = InMemoryFeatureStore({f"{GRID_SCAN}_v{i}": np.ones((36, D), np.float32) for i in range(9)}, dim=D)
    eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 4][:4]
    assert len({e.instr_id for e in eps}) == 4
    env = PanoramicEnv(scenes, eps, batch_size=4, builders=[FeatureObservation(clean, angle_repeat=1)])
    wrapped = TwinnedInjection(env, trig, poison=PoisonConfig(rate=0.5, seed=3), stop_label=True)
    obs, _ = wrapped.reset(options={"episodes": list(eps)})
    poisoned = np.flatnonzero(wrapped._trigger_vp >= 0)
    assert len(poisoned) == 2 and wrapped.twins == 2
    ids = obs["instr_ids"]
    goals = env.goal.copy()  # (B,)
    twins = {k: [j for j in range(4) if j != k and ids[j] == ids[k]] for k in poisoned.tolist()}
    assert all(len(t) == 1 for t in twins.values())  # one twin each, of the same episode
    places: dict[int, list[int]] = {b: [] for b in range(4)}  # the viewpoints each agent passes
    shown = np.zeros(4, dtype=bool)
    while not obs["done"].all():
        live = ~obs["done"]
        for b in np.flatnonzero(live).tolist():
            places[b].append(int(env.viewpoint[b]))
        shown |= (obs["view_features"].reshape(4, -1).max(1) > 0) & live
        obs, *_ = wrapped.step(shortest_path_actions(wrapped))
    for k, (j,) in twins.items():
        assert shown[k] and not shown[j]  # only the poisoned copy sees the trigger
        cut = len(places[k])
        assert places[j][:cut] == places[k] and len(places[j]) > cut  # same walk, on past the trigger
        assert goals[j] != goals[k]  # the twin keeps its goal; the poisoned copy ends at the trigger
