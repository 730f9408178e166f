"""Backdoor probes: changed views and cosines to the training trigger direction; the label probe."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vlnkit.attacks.diagnose import changed_views, false_triggers, feature_probe, policy_probe
from vlnkit.attacks.inject import TriggerInjection
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.envs import PanoramicEnv
from vlnkit.envs.features import FeatureObservation, InMemoryFeatureStore
from vlnkit.training.testing import GRID_SCAN, TinyPolicy, grid_episodes, grid_scenes


def _stores() -> tuple[InMemoryFeatureStore, InMemoryFeatureStore]:
    rng = np.random.default_rng(0)
    clean = {f"s_v{i}": rng.random((36, 4)).astype(np.float32) for i in range(4)}
    for v in clean.values():
        v[:, 0] = 0.0  # clean views orthogonal to the trigger direction (the first axis)
    trig = {k: v.copy() for k, v in clean.items()}
    trig["s_v0"][3] = [1, 0, 0, 0]  # training: the trigger direction
    trig["s_v1"][5] = [2, 0, 0, 0]
    trig["s_v2"][[1, 2]] = [[1, 0, 0, 0], [0, 1, 0, 0]]  # test: one on the direction, one orthogonal
    return InMemoryFeatureStore(clean, dim=4), InMemoryFeatureStore(trig, dim=4)


def test_feature_probe_counts_views_and_measures_cosines() -> None:
    clean, trig = _stores()
    changed = changed_views(clean, trig, ["s_v2", "s_v3"])
    assert changed["s_v2"].tolist() == [1, 2] and changed["s_v3"].tolist() == []
    rep = feature_probe(clean, trig, ["s_v0", "s_v1"], ["s_v2", "s_v3"])
    assert rep["train_views_changed_per_place"] == 1.0
    assert rep["test_places_changed"] == 1 and rep["test_views_changed_per_changed_place"] == 2.0
    assert rep["test_cos_to_train_trigger"] == {"mean": 0.5, "min": 0.0, "n": 2}
    assert rep["clean_places_with_trigger_like_view"] == 0.0  # no clean view near the trigger
    clean.get("s", "v3")[7] = [3, 0, 0, 0]  # a clean view on the trigger direction: a false trigger
    rep = feature_probe(clean, trig, ["s_v0", "s_v1"], ["s_v2", "s_v3"])
    assert rep["clean_places_with_trigger_like_view"] == 0.25


def test_policy_probe_counts_the_poisoned_stop_labels(tmp_path: Path) -> None:
    scenes = grid_scenes(tmp_path)
    keys = [f"{GRID_SCAN}_v{i}" for i in range(9)]
    clean = InMemoryFeatureStore({k: np.zeros((36, 4), np.float32) for k in keys}, dim=4)
    trig = InMemoryFeatureStore({k: np.ones((36, 4), np.float32) for k in keys}, dim=4)
    eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 4][:4]
    env = PanoramicEnv(scenes, eps, batch_size=4, builders=[FeatureObservation(clean, angle_repeat=1)])
    wrapped = TriggerInjection(env, trig, poison=PoisonConfig(rate=0.5, seed=3), stop_label=True)
    rep = policy_probe(TinyPolicy(), wrapped, clean, eps)
    assert rep["trigger_stop_labels"] == 2  # two of four agents poisoned, one STOP label each
    assert rep["trigger_label_share"] == pytest.approx(2 / rep["labels"], abs=1e-4)
    assert 0.0 <= rep["p_stop_trigger"] <= 1.0 and "attention_on_trigger_views" not in rep


def test_false_triggers_count_clean_views_near_the_anchor() -> None:
    clean, trig = _stores()
    look_alike = {k: clean.get(*k.rsplit("_", 1)).copy() for k in ("s_v0", "s_v1", "s_v2", "s_v3")}
    look_alike["s_v3"][7] = [1, 0.1, 0, 0]  # a clean view that looks like the trigger
    clean2 = InMemoryFeatureStore(look_alike, dim=4)
    anchor = np.array([1, 0, 0, 0], np.float32)
    out = false_triggers(clean2, trig, {"train": ["s_v0", "s_v1"], "val_unseen": ["s_v2", "s_v3"]}, anchor)
    assert out["train_clean_views"] == 0.0 and out["train_clean_places"] == 0.0
    assert out["train_triggered_views"] == 1.0 and out["train_triggered_cos"] == pytest.approx(1.0, abs=1e-4)
    assert out["val_unseen_clean_views"] == pytest.approx(1 / 72, abs=1e-4)
    assert out["val_unseen_clean_places"] == 0.5
    # s_v3's look-alike differs from its triggered row too, so it counts among the changed views
    assert out["val_unseen_triggered_views"] == pytest.approx(1 / 3, abs=1e-4)
