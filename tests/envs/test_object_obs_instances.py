"""Per-viewpoint objects (PanoramaObjectObservation), room labels and the noisy-detector transform."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vlnkit.envs import PanoramicEnv
from vlnkit.envs.object_instances import (
    FOCAL,
    ROOM_CLASSES,
    PanoramaObjectObservation,
    RoomLabelObservation,
    box_orientation,
    clip_box,
    mpcat40_of,
)
from vlnkit.envs.object_noise import DetectorNoiseConfig, NoisyObjectObservation
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.scenes.procedural.semantics import MISC, MPCAT40
from vlnkit.scenes.regions import RegionAnnotations

VPS = ["a", "b", "c"]
CENTRE = [300, 220, 40, 40]  # a 40 x 40 box centred in the 640 x 480 image


@pytest.fixture
def line3(tmp_path: Path) -> Scenes:
    """a - b - c on a line along +x (heading 90 deg from a to b)."""
    pos = np.array([[0.0, 0, 0], [2, 0, 0], [4, 0.5, 0]])
    unob = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    write_connectivity(tmp_path / "conn", "s", connectivity_records(VPS, pos, unob))
    return Scenes(tmp_path / "conn", cache=False)


Boxes = dict[str, tuple[str, list[int], list[list[float]]]]  # objId -> (name, view indices, boxes)


def write_boxes(directory: Path, vp: str, objects: Boxes) -> None:
    directory.mkdir(exist_ok=True)
    record = {oid: {"name": n, "visible_pos": v, "bbox2d": b} for oid, (n, v, b) in objects.items()}
    (directory / f"s_{vp}.json").write_text(json.dumps({vp: record}))


def vectors(names: list[str] | tuple[str, ...]) -> np.ndarray:
    """A recognisable 3-d feature per name: (index, len(name), 1)."""
    return np.array([[i, len(n), 1.0] for i, n in enumerate(names)], dtype=np.float32)


def observe(scenes: Scenes, builder: object, starts: list[int], headings: list[float] | None = None) -> dict:
    env = PanoramicEnv(scenes, [], len(starts), scans=["s"], builders=[builder])
    options: dict = {"starts": starts}
    if headings is not None:
        options["headings"] = headings
    obs, _ = env.reset(options=options)
    return obs


@pytest.fixture
def boxes(tmp_path: Path) -> Path:
    d = tmp_path / "BBox"
    write_boxes(d, "a", {
        "1": ("dining#chair", [13], [CENTRE]),  # view 13: heading 30 deg, level
        "2": ("sofa", [12, 13], [[0, 0, 100, 100], [0, 0, 10, 10]]),  # largest in view 12
        "3": ("flux capacitor", [0], [[620, 460, 40, 40]]),  # unknown name; half outside -> clipped
        "4": ("lamp", [5], [[700, 500, 10, 10]]),  # entirely outside the image: dropped
    })
    write_boxes(d, "b", {})  # a viewpoint with zero objects
    return d


def test_objects_orientation_size_category_and_order(line3: Scenes, boxes: Path) -> None:
    builder = PanoramaObjectObservation(ObjectAnnotations(boxes), max_objects=4, name_vectors=vectors)
    obs = observe(line3, builder, [0, 1], headings=[0.0, 0.0])
    assert builder.vocabulary == ("<pad>", "<unk>", "dining#chair", "flux capacitor", "lamp", "sofa")
    assert obs["object_count"].tolist() == [3, 0]
    # largest clipped box first: sofa 100x100, chair 40x40, the clipped 20x20 unknown
    assert obs["object_names"][0].tolist() == [5, 2, 3, 0]
    assert obs["object_category"][0].tolist() == [MPCAT40.index("sofa"), MPCAT40.index("chair"), MISC, 0]
    np.testing.assert_allclose(obs["object_heading"][0, 1], math.radians(30), atol=1e-6)
    np.testing.assert_allclose(obs["object_elevation"][0, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs["object_size"][0, 1], [40 / 640, 40 / 480])
    np.testing.assert_allclose(obs["object_size"][0, 2], [20 / 640, 20 / 480])  # clipped to the image
    np.testing.assert_array_equal(obs["object_features"][0, 0], [5, 4, 1])  # sofa's vector
    assert not obs["object_features"][0, 3].any() and not obs["object_features"][1].any()  # padding: zeros


def test_orientation_is_relative_to_the_agent(line3: Scenes, boxes: Path) -> None:
    builder = PanoramaObjectObservation(ObjectAnnotations(boxes), max_objects=4)
    obs = observe(line3, builder, [0], headings=[math.radians(90)])
    np.testing.assert_allclose(obs["object_heading"][0, 1], math.radians(-60), atol=1e-6)  # to the left
    assert obs["object_features"].shape == (1, 4, 0)  # no name vectors given: F = 0


def test_more_objects_than_the_cap_keeps_the_largest(line3: Scenes, boxes: Path) -> None:
    builder = PanoramaObjectObservation(ObjectAnnotations(boxes), max_objects=1)
    obs = observe(line3, builder, [0])
    assert obs["object_count"].tolist() == [1] and obs["object_names"].tolist() == [[5]]  # the sofa


def test_box_geometry_and_category_names() -> None:
    assert clip_box((-10, 470, 30, 30)) == (0, 470, 20, 10)
    assert clip_box((700, 0, 10, 10))[2] == 0  # nothing inside
    h, e = box_orientation(12, (620, 0, 20, 20))  # right edge, top of a level view facing north
    assert h == pytest.approx(math.atan2(310, FOCAL)) and e > 0
    assert mpcat40_of("kitchen#cabinet") == MPCAT40.index("cabinet")
    assert mpcat40_of("pillow") == MPCAT40.index("cushion")
    assert mpcat40_of("TV") == MPCAT40.index("tv_monitor")
    assert mpcat40_of("flux capacitor") == MISC


def test_bad_cap_and_continuous_env_are_named_errors(boxes: Path) -> None:
    with pytest.raises(ConfigError, match="max_objects"):
        PanoramaObjectObservation(ObjectAnnotations(boxes), max_objects=0)
    with pytest.raises(ConfigError, match="nav-graph"):
        PanoramaObjectObservation(ObjectAnnotations(boxes)).spec(None)


def test_room_labels(line3: Scenes, tmp_path: Path) -> None:
    (tmp_path / "regions").mkdir()
    (tmp_path / "regions" / "s.json").write_text(json.dumps(
        {"a": {"room": "kitchen", "doorway": False}, "b": {"room": "attic", "doorway": False}}))
    obs = observe(line3, RoomLabelObservation(RegionAnnotations(tmp_path / "regions")), [0, 1, 2])
    assert obs["room_label"].tolist() == [ROOM_CLASSES.index("kitchen"), -1, -1]  # unknown type, no label


def noisy(boxes: Path, **rates: float) -> NoisyObjectObservation:
    inner = PanoramaObjectObservation(ObjectAnnotations(boxes), max_objects=4, name_vectors=vectors)
    return NoisyObjectObservation(inner, DetectorNoiseConfig(**rates))


def test_noise_off_changes_nothing(line3: Scenes, boxes: Path) -> None:
    clean = observe(line3, PanoramaObjectObservation(ObjectAnnotations(boxes), max_objects=4,
                                                     name_vectors=vectors), [0, 1])
    same = observe(line3, noisy(boxes), [0, 1])
    for key, value in clean.items():
        np.testing.assert_array_equal(same[key], value, err_msg=key)


def test_drop_removes_objects_and_keeps_the_rest_in_front(line3: Scenes, boxes: Path) -> None:
    assert observe(line3, noisy(boxes, drop=1.0), [0])["object_count"].tolist() == [0]
    counts, names = [], []
    for seed in range(30):
        obs = observe(line3, noisy(boxes, drop=0.5, seed=seed), [0])
        n = int(obs["object_count"][0])
        counts.append(n)
        names.append(obs["object_names"][0].tolist())
        assert all(x > 0 for x in names[-1][:n]) and not any(names[-1][n:])  # kept first, padding after
        assert obs["object_names"][0, :n].tolist() == [x for x in [5, 2, 3] if x in names[-1][:n]]
    assert 0 < np.mean(counts) < 3  # some dropped, some kept
    again = [observe(line3, noisy(boxes, drop=0.5, seed=s), [0])["object_names"][0].tolist()
             for s in range(30)]
    assert again == names  # seeded


def test_confuse_renames_with_matching_feature_and_category(line3: Scenes, boxes: Path) -> None:
    builder = noisy(boxes, confuse=1.0, seed=1)
    obs = observe(line3, builder, [0])
    names = obs["object_names"][0, :3]
    assert (names >= 2).all() and obs["object_names"][0, 3] == 0  # real names only; padding untouched
    np.testing.assert_array_equal(obs["object_features"][0, :3, 0], names)  # feature of the new name
    assert obs["object_category"][0, :3].tolist() == [mpcat40_of(builder.inner.vocabulary[i]) for i in names]


def test_jitter_moves_real_objects_only(line3: Scenes, boxes: Path) -> None:
    clean = observe(line3, noisy(boxes), [0, 1])
    obs = observe(line3, noisy(boxes, jitter=0.2, seed=3), [0, 1])
    assert not np.allclose(obs["object_heading"][0, :3], clean["object_heading"][0, :3])
    assert not obs["object_heading"][0, 3] and not obs["object_heading"][1].any()  # padding stays 0
    assert (obs["object_size"] >= 0).all() and (obs["object_size"] <= 1).all()


def test_noise_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="drop"):
        DetectorNoiseConfig(drop=1.5)
    with pytest.raises(ConfigError, match="jitter"):
        DetectorNoiseConfig(jitter=-1.0)


def test_noise_is_a_pure_function_of_seed_and_viewpoint(line3: Scenes, boxes: Path) -> None:
    rates = {"drop": 0.5, "confuse": 0.5, "jitter": 0.3}
    builder = noisy(boxes, seed=4, **rates)
    env = PanoramicEnv(line3, [], 3, scans=["s"], builders=[builder])
    first, _ = env.reset(options={"starts": [0, 1, 0], "headings": [0.0, 0.0, 0.0]})
    for _ in range(3):  # more builds, other batch neighbours and a partial reset change nothing
        env.reset(options={"starts": [2, 0, 1]})
    env.reset(options={"starts": [0], "headings": [0.0], "mask": np.array([False, True, False])})
    later = env.observe()
    alone = observe(line3, noisy(boxes, seed=4, **rates), [0], headings=[0.0])
    for key in first:
        if key.startswith("object_"):
            np.testing.assert_array_equal(first[key][0], first[key][2], err_msg=key)  # same place, same view
            np.testing.assert_array_equal(later[key][1], first[key][0], err_msg=key)
            np.testing.assert_array_equal(alone[key][0], first[key][0], err_msg=key)
    assert first["object_count"][1] == 0 and not first["object_names"][1].any()  # zero objects stay zero
    other = [observe(line3, noisy(boxes, seed=s, **rates), [0], headings=[0.0]) for s in range(5, 15)]
    assert any(not np.array_equal(o["object_heading"], alone["object_heading"]) for o in other)  # seeded


def test_confuse_never_reports_the_objects_own_name(line3: Scenes, boxes: Path) -> None:
    clean = observe(line3, noisy(boxes), [0])["object_names"][0, :3]
    for seed in range(20):
        names = observe(line3, noisy(boxes, confuse=1.0, seed=seed), [0])["object_names"][0, :3]
        assert (names != clean).all() and (names >= 2).all()
