"""Observation -> model inputs: feature composition, pooled GloVe object features."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from agent_fixtures import REAL_SCANS, ToyWorld

from vlnkit.agents.encoders import (
    IMAGE_AREA,
    OBJECT_DIM,
    REGION_DIM,
    FeatureConfig,
    ObjectFeatureObservation,
    RegionFeatureObservation,
    current_view_inputs,
    object_name_vectors,
    pool_objects,
    pose_indices,
    target_inputs,
    view_inputs,
)
from vlnkit.agents.text import glove
from vlnkit.datasets.episode import Episode
from vlnkit.envs import FeatureObservation, LowLevelEnv, ObjectObservation, PanoramicEnv, angle_features
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.scenes.regions import RegionAnnotations


def test_feature_config_dims() -> None:
    assert FeatureConfig().view_dim == 128 and FeatureConfig().target_dim == 129
    both = FeatureConfig(use_images=True, image_dim=16, use_objects=True, angle_repeat=2)
    assert both.content_dim == 16 + OBJECT_DIM and both.view_dim == 16 + OBJECT_DIM + 8
    with pytest.raises(ConfigError, match=r"FeatureConfig\.angle_repeat: expected an integer >= 1, got 0"):
        FeatureConfig(angle_repeat=0)
    with pytest.raises(ConfigError, match=r"FeatureConfig\.use_images: expected true/false, got 1"):
        FeatureConfig(use_images=1)  # type: ignore[arg-type]


def test_pool_objects_is_an_area_weighted_mean_plus_coverage_and_count() -> None:
    vectors = np.array([[0, 0], [0, 0], [1, 0], [0, 1]], dtype=np.float32)  # ids 0 pad, 1 unk
    names = np.array([[2, 3, 0], [0, 0, 0]])  # (2 views, M=3)
    areas = np.array([[0.1, 0.3, 0.0], [0, 0, 0]]) * IMAGE_AREA
    pooled = pool_objects(names, areas, np.array([2, 0]), vectors)  # (2, 4)
    np.testing.assert_allclose(pooled[0], [0.25, 0.75, 0.4, math.log(3)], rtol=1e-4)
    np.testing.assert_array_equal(pooled[1], [0, 0, 0, 0])


def test_object_name_vectors_use_glove_means() -> None:
    vec = object_name_vectors(["<pad>", "<unk>", "kitchen#counter", "zzqxvbn"])
    assert vec.shape == (4, 50) and not vec[[0, 1, 3]].any()
    np.testing.assert_allclose(vec[2], (glove().get("kitchen") + glove().get("counter")) / 2, rtol=1e-6)


Objects = dict[str, tuple[str, list[int], list[list[float]]]]  # id -> (name, views, boxes)


def _bbox(directory: Path, viewpoint: str, objects: Objects) -> None:
    data = {viewpoint: {oid: {"name": name, "visible_pos": views, "bbox2d": boxes}
                        for oid, (name, views, boxes) in objects.items()}}
    (directory / f"toy_{viewpoint}.json").write_text(json.dumps(data))


def test_object_features_by_hand(toy: ToyWorld, tmp_path: Path) -> None:
    bbox = tmp_path / "BBox"
    bbox.mkdir()
    quarter = [0, 0, 320, 240]  # a quarter of the 640 x 480 frame
    _bbox(bbox, "v0", {"1": ("kitchen#counter", [12], [quarter]),
                       "2": ("chair", [12, 13], [quarter, quarter])})
    builder = ObjectFeatureObservation(ObjectAnnotations(bbox))
    env = PanoramicEnv(toy.scenes, toy.episodes[:1], batch_size=1, builders=[builder])
    obs, _ = env.reset()  # at v0, heading index 0: v1 (north) is seen in view 12
    counter, chair = object_name_vectors(["kitchen#counter", "chair"])
    view12 = obs["view_object_features"][0, 12]
    np.testing.assert_allclose(view12[:50], (counter + chair) / 2, rtol=1e-4)
    np.testing.assert_allclose(view12[50:], [0.5, math.log(3)], rtol=1e-5)
    np.testing.assert_allclose(obs["view_object_features"][0, 13, :50], chair, rtol=1e-5)
    assert not obs["view_object_features"][0, 0].any()
    slot = int(np.flatnonzero(obs["candidate_view_index"][0] == 12)[0])
    np.testing.assert_array_equal(obs["candidate_object_features"][0, slot], view12)
    assert not obs["candidate_object_features"][0, ~obs["candidate_mask"][0]].any()
    other = PanoramicEnv(toy.scenes, toy.episodes[:1], batch_size=1, builders=[builder])  # e.g. a val env
    np.testing.assert_array_equal(other.reset()[0]["view_object_features"], obs["view_object_features"])
    assert builder.table_for(env.tables) is builder.table_for(env.tables)  # both scan sets stay cached
    assert builder.table_for(other.tables) is not builder.table_for(env.tables)


def test_region_features_label_targets_and_the_views_showing_them(toy: ToyWorld, tmp_path: Path) -> None:
    labels = {"v0": ("kitchen", False), "v1": ("hallway", True), "v2": ("living room", False)}  # v3, v4: none
    records = {vp: {"room": room, "doorway": door} for vp, (room, door) in labels.items()}
    (tmp_path / "toy.json").write_text(json.dumps(records))
    env = PanoramicEnv(toy.scenes, toy.episodes[:1], batch_size=1,
                       builders=[RegionFeatureObservation(RegionAnnotations(tmp_path))])
    obs, _ = env.reset()  # at v0, heading index 0: candidates v1 (view 12), v2 and v4
    kitchen, hallway, living = object_name_vectors(["kitchen", "hallway", "living room"])
    cands = obs["candidate_region_features"][0]  # (K, 51)
    assert cands.shape[-1] == REGION_DIM
    expected = {"v1": np.r_[hallway, 1.0], "v2": np.r_[living, 0.0], "v4": np.zeros(REGION_DIM)}
    for slot in np.flatnonzero(obs["candidate_mask"][0]):
        vp = env.tables.viewpoint_ids[obs["candidate_viewpoint"][0, slot]]
        np.testing.assert_allclose(cands[slot], expected[vp], rtol=1e-6)
        np.testing.assert_array_equal(obs["view_region_features"][0, obs["candidate_view_index"][0, slot]],
                                      cands[slot])  # the view showing a candidate takes its room
    shown = set(obs["candidate_view_index"][0, obs["candidate_mask"][0]].tolist())
    other = next(v for v in range(36) if v not in shown)
    own = obs["view_region_features"][0, other]  # a view showing no candidate: the agent's own room
    np.testing.assert_allclose(own, np.r_[kitchen, 0.0], rtol=1e-6)
    assert not cands[~obs["candidate_mask"][0]].any()
    config = FeatureConfig(use_regions=True, angle_repeat=2)
    assert config.content_dim == REGION_DIM and target_inputs(obs, config).shape[-1] == REGION_DIM + 9


def test_composition_order_and_padding(toy: ToyWorld) -> None:
    config = FeatureConfig(use_images=True, image_dim=16, angle_repeat=2)
    env = PanoramicEnv(toy.scenes, toy.episodes[:2], batch_size=2, builders=[FeatureObservation(toy.store)])
    obs, _ = env.reset()
    views = view_inputs(obs, config)  # (2, 36, 24)
    assert views.shape == (2, 36, 24) and views.dtype == np.float32
    np.testing.assert_array_equal(views[..., :16], obs["view_features"])
    angles = obs["view_angles"]
    np.testing.assert_allclose(views[..., 16:], angle_features(angles[..., 0], angles[..., 1], 2), rtol=1e-6)
    cands = target_inputs(obs, config)  # (2, K, 25)
    mask = obs["candidate_mask"]
    np.testing.assert_array_equal(cands[..., :16][mask], obs["candidate_features"][mask])
    np.testing.assert_allclose(cands[..., -1][mask], obs["candidate_distance"][mask], rtol=1e-6)
    assert not cands[~mask].any()
    with pytest.raises(ConfigError, match="image_dim: expected the store's feature size 16"):
        view_inputs(obs, FeatureConfig(use_images=True, image_dim=32))


def test_missing_builders_are_named(toy: ToyWorld) -> None:
    env = PanoramicEnv(toy.scenes, toy.episodes[:1], batch_size=1)
    obs, _ = env.reset()
    assert view_inputs(obs, FeatureConfig()).shape == (1, 36, 128)  # geometry needs no builder
    with pytest.raises(ConfigError, match=r"'view_features'.*FeatureObservation"):
        view_inputs(obs, FeatureConfig(use_images=True))
    with pytest.raises(ConfigError, match=r"'candidate_object_features'.*ObjectFeatureObservation"):
        target_inputs(obs, FeatureConfig(use_objects=True))


def test_current_view_is_the_view_index_row(toy: ToyWorld) -> None:
    config = FeatureConfig(use_images=True, image_dim=16, angle_repeat=3)
    env = LowLevelEnv(toy.scenes, toy.episodes[:4], batch_size=4, builders=[FeatureObservation(toy.store)])
    obs, _ = env.reset()
    obs, *_ = env.step(np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1], [0, -1, 0]]))
    rows = np.arange(4)
    np.testing.assert_allclose(current_view_inputs(obs, config),
                               view_inputs(obs, config)[rows, obs["view_index"]], atol=1e-6)
    pose = pose_indices(obs)
    assert pose["heading_index"].tolist() == env.heading_index.tolist()
    assert pose["elevation_index"].tolist() == env.elevation_index.tolist()


@pytest.mark.realdata
def test_real_object_features_pool_the_raw_object_keys(real_scenes: Scenes, real_episodes: list[Episode],
                                                       real_objects: ObjectObservation) -> None:
    builder = ObjectFeatureObservation(real_objects)
    episodes = [e for e in real_episodes if e.scan == REAL_SCANS[0]][:4]
    env = PanoramicEnv(real_scenes, episodes, batch_size=4, builders=[real_objects, builder])
    obs, _ = env.reset()
    vectors = object_name_vectors(real_objects.vocabulary)
    names, areas, counts = obs["view_object_names"], obs["view_object_areas"], obs["view_object_count"]
    expected = pool_objects(names, areas, counts, vectors)
    np.testing.assert_allclose(obs["view_object_features"], expected, rtol=1e-5, atol=1e-6)
    assert (obs["view_object_count"] > 0).mean() > 0.1  # REVERIE annotates a view in 3-4 here
    config = FeatureConfig(use_objects=True, angle_repeat=4)
    assert view_inputs(obs, config).shape == (4, 36, OBJECT_DIM + 16)
    assert target_inputs(obs, config).shape == (4, obs["candidate_mask"].shape[1], OBJECT_DIM + 17)
