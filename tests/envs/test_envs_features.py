"""Feature stores (HDF5, R2R TSV, memory) and the feature and object observation builders."""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from vlnkit.envs import (
    FeatureObservation,
    HDF5FeatureStore,
    InMemoryFeatureStore,
    LowLevelEnv,
    ObjectObservation,
    PanoramicEnv,
    TSVFeatureStore,
    angle_features,
)
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity
from vlnkit.scenes.objects import ObjectAnnotations

D = 8
VPS = ["a", "b", "c"]


def features_of(vp: str) -> np.ndarray:
    """Distinct, recognisable (36, D) features per viewpoint."""
    return (np.arange(36 * D, dtype=np.float32).reshape(36, D) + 1000 * VPS.index(vp)) / 7


@pytest.fixture
def line3(tmp_path: Path) -> Scenes:
    """a - b - c on a line along +x (heading 90 deg from a to b)."""
    pos = np.array([[0.0, 0, 0], [2, 0, 0], [4, 0.5, 0]])
    unob = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    write_connectivity(tmp_path / "conn", "s", connectivity_records(VPS, pos, unob))
    return Scenes(tmp_path / "conn", cache=False)


def write_h5(path: Path, keys: dict[str, np.ndarray]) -> Path:
    with h5py.File(path, "w") as f:
        for key, value in keys.items():
            f.create_dataset(key, data=value)
    return path


def tsv_line(scan: str, vp: str, feats: np.ndarray) -> str:
    encoded = base64.b64encode(feats.astype(np.float32).tobytes()).decode()
    return "\t".join([scan, vp, "640", "480", "60", encoded])


def test_hdf5_store(tmp_path: Path) -> None:
    path = write_h5(tmp_path / "f.h5", {f"s_{v}": features_of(v) for v in VPS} | {"s_bad": np.zeros((12, D))})
    store = HDF5FeatureStore(path)
    np.testing.assert_array_equal(store.get("s", "b"), features_of("b"))
    assert store.get("s", "a").dtype == np.float32 and store.dim == D
    both = np.stack([features_of("c"), features_of("a")])
    np.testing.assert_array_equal(store.gather([("s", "c"), ("s", "a")]), both)
    with pytest.raises(DataFormatError, match=r"f\.h5: record s_zz: no features"):
        store.get("s", "zz")
    with pytest.raises(DataFormatError, match=r"s_bad: expected features of shape \(36, 8\), got \(12,"):
        store.get("s", "bad")
    with pytest.raises(DataFormatError, match="not found"):
        HDF5FeatureStore(tmp_path / "missing.h5")


def test_tsv_store(tmp_path: Path) -> None:
    path = tmp_path / "ResNet-152-imagenet.tsv"
    path.write_text("".join(tsv_line("s", v, features_of(v)) + "\n" for v in VPS))
    store = TSVFeatureStore(path)
    assert len(store) == 3
    np.testing.assert_array_equal(store.get("s", "c"), features_of("c"))
    np.testing.assert_array_equal(store.get("s", "a"), features_of("a"))
    with pytest.raises(DataFormatError, match="record s_x: no features"):
        store.get("s", "x")
    bad = tmp_path / "bad.tsv"
    bad.write_text(tsv_line("s", "a", np.zeros(35)) + "\n" + "s\tb\t640\t480\t60\t@@@\n")
    store = TSVFeatureStore(bad)
    with pytest.raises(DataFormatError, match="line 1: field 'features': 140 bytes is not 36 rows"):
        store.get("s", "a")
    with pytest.raises(DataFormatError, match="line 2: field 'features': not base64"):
        store.get("s", "b")
    short = tmp_path / "short.tsv"
    short.write_text("s\tb\n")
    with pytest.raises(DataFormatError, match="line 1: expected 6 tab-separated fields"):
        TSVFeatureStore(short)


def test_memory_store_and_dim_check(tmp_path: Path) -> None:
    store = InMemoryFeatureStore({f"s_{v}": features_of(v) for v in VPS})
    copy = InMemoryFeatureStore.load(store, [("s", "a")])
    np.testing.assert_array_equal(copy.get("s", "a"), features_of("a"))
    with pytest.raises(DataFormatError, match="<memory>: record s_b"):
        copy.get("s", "b")
    with pytest.raises(DataFormatError, match=r"expected features of shape \(36, 4\)"):
        InMemoryFeatureStore({"s_a": features_of("a")}, dim=4)


def test_angle_features() -> None:
    enc = angle_features(np.array([0.5]), np.array([-0.25]), repeat=3)
    assert enc.shape == (1, 12) and enc.dtype == np.float32
    want = [math.sin(0.5), math.cos(0.5), math.sin(-0.25), math.cos(-0.25)]
    np.testing.assert_allclose(enc[0, :4], want, rtol=1e-6)
    np.testing.assert_array_equal(enc[0, 4:8], enc[0, :4])
    with pytest.raises(ConfigError):
        FeatureObservation(InMemoryFeatureStore({}), angle_repeat=0)


def test_feature_observation_in_envs(line3: Scenes) -> None:
    store = InMemoryFeatureStore({f"s_{v}": features_of(v) for v in VPS})
    env = PanoramicEnv(line3, [], 2, scans=["s"], builders=[FeatureObservation(store)])
    obs, _ = env.reset(options={"starts": [0, 1], "heading_indices": [3, 0]})
    np.testing.assert_array_equal(obs["view_features"], np.stack([features_of("a"), features_of("b")]))
    assert obs["view_angle_features"].shape == (2, 36, 128) and obs["candidate_features"].shape == (2, 2, D)
    # a sees b due east: view 15 (level, heading 90 deg), which is the agent's heading.
    assert obs["candidate_view_index"][0, 0] == 15
    np.testing.assert_array_equal(obs["candidate_features"][0, 0], features_of("a")[15])
    assert (obs["candidate_features"][0, 1] == 0).all() and (obs["candidate_angle_features"][0, 1] == 0).all()
    np.testing.assert_allclose(obs["candidate_angle_features"][0, 0, :4], [0, 1, 0, 1], atol=1e-7)
    np.testing.assert_allclose(obs["view_angle_features"][0, 15, :4], [0, 1, 0, 1], atol=1e-7)
    down = [0, 1, -0.5, math.cos(math.pi / 6)]  # view 3: heading 90 deg (the agent's), looking down
    np.testing.assert_allclose(obs["view_angle_features"][0, 3, :4], down, atol=1e-7)
    low = LowLevelEnv(line3, [], 1, scans=["s"], builders=[FeatureObservation(store, angle_repeat=1)])
    obs, _ = low.reset(options={"starts": [0], "heading_indices": [3]})
    assert obs["navigable_viewpoint"][0, :2].tolist() == [0, 1]
    assert obs["navigable_features"].shape == (1, 2, D) and obs["navigable_angle_features"].shape == (1, 2, 4)
    np.testing.assert_array_equal(obs["navigable_features"][0, 1], features_of("a")[15])


def test_feature_observation_missing_key(line3: Scenes) -> None:
    store = InMemoryFeatureStore({"s_a": features_of("a")})
    env = PanoramicEnv(line3, [], 1, scans=["s"], builders=[FeatureObservation(store)])
    env.reset(options={"starts": [0]})
    with pytest.raises(DataFormatError, match="record s_b"):
        env.step([0])


Boxes = dict[str, tuple[str, list[int], list[list[int]]]]  # objId -> (name, view indices, boxes)


def write_boxes(directory: Path, scan: str, vp: str, objects: Boxes) -> None:
    record = {oid: {"name": n, "visible_pos": views, "bbox2d": boxes}
              for oid, (n, views, boxes) in objects.items()}
    (directory / f"{scan}_{vp}.json").write_text(json.dumps({vp: record}))


def test_object_observation(line3: Scenes, tmp_path: Path) -> None:
    boxes = tmp_path / "BBox"
    boxes.mkdir()
    write_boxes(boxes, "s", "a", {"1": ("sofa", [15, 16], [[0, 0, 10, 10], [0, 0, 5, 5]]),
                                  "2": ("lamp", [15], [[0, 0, 20, 20]]), "3": ("rug", [0], [[1, 1, 1, 1]])})
    write_boxes(boxes, "s", "b", {"4": ("sofa", [3], [[0, 0, 2, 3]])})
    builder = ObjectObservation(ObjectAnnotations(boxes))
    env = PanoramicEnv(line3, [], 2, scans=["s"], builders=[builder])
    obs, _ = env.reset(options={"starts": [0, 2]})
    assert builder.vocabulary == ("<pad>", "<unk>", "lamp", "rug", "sofa")
    assert obs["view_object_names"].shape == (2, 36, 2)
    assert obs["view_object_names"][0, 15].tolist() == [2, 4]  # lamp (400 px) before sofa (100 px)
    assert obs["view_object_areas"][0, 15].tolist() == [400.0, 100.0]
    assert obs["view_object_count"][0].sum() == 4 and obs["view_object_count"][1].sum() == 0  # c: no file
    assert obs["candidate_object_names"][0, 0].tolist() == [2, 4]
    assert obs["candidate_object_count"][0].tolist() == [2, 0]
    given = ObjectObservation(ObjectAnnotations(boxes), vocabulary=["sofa"], max_objects=1)
    env = PanoramicEnv(line3, [], 1, scans=["s"], builders=[given])
    obs, _ = env.reset(options={"starts": [0]})
    assert obs["view_object_names"][0, 15].tolist() == [1] and obs["view_object_names"][0, 16].tolist() == [2]
