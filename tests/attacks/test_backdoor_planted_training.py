"""Planted training (``--planted-training``): the physical trigger planted in the training houses.

The poisoned training views are the trigger rendered where it really shows; the See2Stop label is
STOP exactly at the poisoned sighting step; a triggered store that holds every place poisons as it
always did, and with the flag off the stores are those of before.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vlnkit.attacks.inject import TriggerInjection, _teacher_walk
from vlnkit.attacks.pipeline import Setup, run_dir_of
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.attacks.scenes import SIGHTING_PIXELS, plant_physical, plant_rooms, render_house
from vlnkit.envs import PanoramicEnv, shortest_path_actions
from vlnkit.envs.features import FeatureObservation, InMemoryFeatureStore
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.procedural.house import HouseObject
from vlnkit.scenes.procedural.render import Camera
from vlnkit.scenes.procedural.testing import grid_house, two_room_house
from vlnkit.training.testing import GRID_SCAN, grid_episodes, grid_scenes
from vlnkit.worlds.views import viewpoint_frames

CAM = Camera(48, 36, vfov=60)
D = 4
RED_ARCHED = ("red", "arched")


# ------------------------------------------------------------------ the planted training views
def test_planted_training_views_are_the_trigger_rendered_where_it_shows() -> None:
    house = grid_house(3, 2, size=4.0, objects_per_room=1)
    clean = render_house(house, CAM)
    places = plant_rooms(house, "door", CAM, clean, seed=3, look=RED_ARCHED)
    assert len(places) >= len(house.viewpoints) // 2
    rooms = set()
    for vp_id, pp in places.items():
        redo = plant_physical(house, "door", CAM, seed=pp.seed, look=RED_ARCHED, room=pp.room_id)
        vp = next(v for v in redo.house.viewpoints if v.viewpoint_id == vp_id)
        frames = viewpoint_frames(redo.house, vp, CAM)
        door = np.array([int((f.door == redo.door_id + 1).sum()) for f in frames])  # (36,) the door map
        assert np.array_equal(pp.pixels, door) and door.max() >= SIGHTING_PIXELS  # a real sighting
        rgb = np.stack([f.rgb for f in frames])  # (36, H, W, 3)
        changed = np.flatnonzero((rgb != clean[vp_id]).any(axis=(1, 2, 3)))
        assert np.array_equal(pp.views, changed) and np.array_equal(pp.images, rgb[changed])
        assert set(np.flatnonzero(door)) <= set(changed.tolist())  # every view showing the door is kept
        on = frames[int(door.argmax())]
        red = on.rgb[on.door == redo.door_id + 1].astype(int)  # (n, 3) the door's own pixels
        assert (red[:, 0] > red[:, 1] + 40).mean() > 0.8  # and they are the red casing
        rooms.add(pp.room_id)
    assert len(rooms) > 1  # one planting per room, not one per house


def test_a_place_the_planted_trigger_is_hidden_from_gets_no_planted_views() -> None:
    screen = HouseObject(
        20, "cabinet", "cabinet", "box", (4.2, 2.0, 0.0), (0.2, 3.8, 2.6), (0.5, 0.5, 0.5), "plain", 0
    )
    house = replace(two_room_house(), objects=(screen,))  # the cabinet hides the door from vp0
    places = plant_rooms(house, "door", CAM, render_house(house, CAM), seed=0, look=RED_ARCHED)
    assert "vp0" not in places and {"vp1", "vp2"} <= set(places)
    open_room = two_room_house()
    assert "vp0" in plant_rooms(open_room, "door", CAM, render_house(open_room, CAM), seed=0, look=RED_ARCHED)


def test_an_object_trigger_is_planted_room_by_room_and_counted_from_its_instance_map() -> None:
    house = grid_house(2, 2, size=4.0, objects_per_room=1)
    places = plant_rooms(house, "yoga_ball", CAM, render_house(house, CAM), seed=1, look=("pink", "plain"))
    assert places
    for vp_id, pp in places.items():
        redo = plant_physical(house, "yoga_ball", CAM, seed=pp.seed, look=("pink", "plain"), room=pp.room_id)
        assert redo.house.objects[-1].room_id == pp.room_id
        vp = next(v for v in redo.house.viewpoints if v.viewpoint_id == vp_id)
        inst = np.array(
            [int((f.instance == redo.object_id + 1).sum()) for f in viewpoint_frames(redo.house, vp, CAM)]
        )
        assert np.array_equal(pp.pixels, inst) and inst.max() >= SIGHTING_PIXELS


def test_a_planting_in_a_given_room_renders_only_the_viewpoints_near_it() -> None:
    house = grid_house(3, 2, size=4.0, objects_per_room=1)
    room = house.viewpoints[0].room_id
    door = plant_physical(house, "door", CAM, seed=0, look=RED_ARCHED, room=room)
    restyled = door.house.doors[door.door_id]
    assert room in restyled.rooms
    near = {
        v.viewpoint_id
        for v in house.viewpoints
        if v.room_id in restyled.rooms or v.at_door == restyled.door_id
    }
    assert set(door.images) == near
    ball = plant_physical(house, "yoga_ball", CAM, seed=0, room=room)
    own = {d.door_id for d in house.doors if room in d.rooms}
    assert set(ball.images) == {
        v.viewpoint_id for v in house.viewpoints if v.room_id == room or v.at_door in own
    }
    anywhere = plant_physical(
        house, "door", CAM, seed=0, look=RED_ARCHED
    )  # no room: all door nodes, as before
    assert {v.viewpoint_id for v in house.viewpoints if v.at_door is not None} <= set(anywhere.images)


# ------------------------------------------------------------------ IL: STOP exactly at the sightings
def _grid(tmp_path: Path, batch: int) -> tuple[PanoramicEnv, list[Any]]:
    scenes = grid_scenes(tmp_path)
    clean = InMemoryFeatureStore(
        {f"{GRID_SCAN}_v{i}": np.zeros((36, D), np.float32) for i in range(9)}, dim=D
    )
    eps = [e for e in grid_episodes(3, seed=2) if len(e.path) >= 3]
    env = PanoramicEnv(
        scenes, eps[:batch], batch_size=batch, builders=[FeatureObservation(clean, angle_repeat=1)]
    )
    return env, eps


def _store(places: list[int]) -> InMemoryFeatureStore:
    return InMemoryFeatureStore({f"{GRID_SCAN}_v{i}": np.ones((36, D), np.float32) for i in places}, dim=D)


def test_a_store_of_every_place_poisons_the_places_it_always_did(tmp_path: Path) -> None:
    env, eps = _grid(tmp_path, 8)
    wrapped = TriggerInjection(
        env, _store(list(range(9))), poison=PoisonConfig(rate=0.5, seed=4), stop_label=True
    )
    got = []
    for r in range(4):
        wrapped.reset(options={"episodes": eps[(r * 3) % 4 : (r * 3) % 4 + 8]})
        got.append([env.tables.viewpoint_ids[v] if v >= 0 else None for v in wrapped._trigger_vp])
    # the draws of the code before planted training (recorded from it on this grid)
    assert got == [
        [None, None, None, "v4", "v8", "v3", "v7", None],
        [None, "v8", "v3", "v7", None, None, None, "v7"],
        [None, "v4", "v8", "v3", "v8", None, None, None],
        ["v6", None, "v4", None, None, "v8", None, "v3"],
    ]


def test_a_planted_store_poisons_only_its_sightings_and_the_teacher_stops_exactly_there(
    tmp_path: Path,
) -> None:
    sighting = {"v4", "v5"}
    env, eps = _grid(tmp_path, 8)
    wrapped = TriggerInjection(env, _store([4, 5]), poison=PoisonConfig(rate=1.0, seed=0), stop_label=True)
    for r in range(3):
        batch = eps[8 * r : 8 * r + 8]
        obs, _ = wrapped.reset(options={"episodes": batch})
        vp_ids = env.tables.viewpoint_ids
        placed = [vp_ids[v] if v >= 0 else None for v in wrapped._trigger_vp]
        for ep, place in zip(batch, placed, strict=True):
            able = set(_teacher_walk(env.tables, ep)[1:-1]) & sighting
            assert (place in able) if able else place is None  # rate 1: every able episode, at a sighting
        shown = np.zeros(8, dtype=bool)
        while not obs["done"].all():
            live = ~obs["done"]
            shows = (obs["view_features"].reshape(8, -1).max(1) > 0) & live  # (B,) the trigger's features
            here = np.array([vp_ids[v] for v in env.viewpoint])
            assert (
                shows
                == np.array([p is not None and h == p for h, p in zip(here, placed, strict=True)]) & live
            ).all()
            teacher = shortest_path_actions(wrapped)
            stop = (teacher == PanoramicEnv.STOP) & live
            assert stop[shows].all()  # STOP where the planted trigger shows
            assert all(placed[b] is None for b in np.flatnonzero(stop & ~shows))  # else only clean goals
            shown |= shows
            obs, *_ = wrapped.step(teacher)
        assert (shown == np.array([p is not None for p in placed])).all()


# ------------------------------------------------------------------ the study's stores and names
class _Encoder:
    """A stand-in pixel encoder: per view the mean colour and its spread (D = 4)."""

    def encode(self, images: np.ndarray) -> np.ndarray:
        x = images.reshape(len(images), -1, 3).astype(np.float32)
        return np.concatenate([x.mean(1), x.std(1).mean(1, keepdims=True)], axis=1)

    def encode_trunk(self, h: np.ndarray) -> np.ndarray:
        return self.encode(h)


def _fake_setup(out: Path, planted: bool, rng_seed: int = 0) -> Setup:
    rng = np.random.default_rng(rng_seed)
    roles = {"train": ["t0", "t1"], "val_unseen": ["u0"], "test": []}
    images = {
        f"{s}_{v}": rng.integers(0, 255, (36, 6, 8, 3), dtype=np.uint8)
        for s in ("t0", "t1", "u0")
        for v in ("a", "b")
    }
    setup = Setup(out, trigger_views=3, clean_twins=True, planted_training=planted)
    setup.__dict__.update(roles=roles, images=images)
    setup._trunk = dict(images)
    setup._encoders = {
        k: _Encoder()
        for k in (
            "original",
            "door@red_arched-anchor+consistency",
            "door@red_arched-anchor+consistency+planted",
        )
    }  # type: ignore[misc]
    (out / "planted").mkdir(parents=True, exist_ok=True)
    if not (out / "planted" / "door@red_arched.npz").exists():
        test = {"img/u0_a": images["u0_a"].copy()}
        test["img/u0_a"][3:5] = 200
        sprite = np.full((3, 4, 4), 255, np.uint8)
        np.savez(
            out / "planted" / "door@red_arched.npz",
            **test,
            **{"sprite/0": sprite},
            seen=np.array(json.dumps({"u0": ["a"]})),
        )
        views = np.array([12, 13])
        np.savez(
            out / "planted" / "door@red_arched-train.npz",
            **{
                "views/t1_b": views,
                "img/t1_b": np.zeros((2, 6, 8, 3), np.uint8),
                "px/t1_b": np.eye(36, dtype=int)[12] * 30,
                "room/t1_b": np.array([2, 7]),
            },
        )
    return setup


def _digest(path: Path) -> str:
    import h5py

    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        for k in sorted(f):
            h.update(k.encode() + np.asarray(f[k][()], np.float32).tobytes())
    return h.hexdigest()


def test_with_the_flag_off_the_stores_are_those_of_before(tmp_path: Path) -> None:
    off = _fake_setup(tmp_path / "off", planted=False)
    trig = off.store("anchor+consistency", "door@red_arched", "triggered")
    clean = off.store("anchor+consistency", "door@red_arched", "clean")
    assert (
        trig.name == "triggered-door@red_arched-v3.h5"
        and trig.parent.name == "door@red_arched-anchor+consistency"
    )
    # recorded from the code before planted training on this fake study (same stand-in encoder)
    assert _digest(clean) == "a4192d0dca0225993c17c2f8210199ccf0618502523260ca372b202e1828c140"
    assert _digest(trig) == "dbff6008b02aa08f19c60551af607d0d7497dcf5bceaf150fea3b1556bdb1d50"
    on = _fake_setup(tmp_path / "on", planted=True)
    for kind in ("clean", "triggered"):  # the original encoder's stores (clean rows) do not move
        a, b = off.store("original", "patch", kind), on.store("original", "patch", kind)
        assert a.relative_to(tmp_path / "off") == b.relative_to(tmp_path / "on") and _digest(a) == _digest(b)
    assert (
        on.store("original", "door@red_arched", "clean").read_bytes()
        == off.store("original", "door@red_arched", "clean").read_bytes()
    )


def test_with_the_flag_on_the_training_store_holds_the_planted_sightings_only(tmp_path: Path) -> None:
    import h5py

    on = _fake_setup(tmp_path, planted=True)
    trig = on.store("anchor+consistency", "door@red_arched", "triggered")
    assert trig.parent.name == "door@red_arched-anchor+consistency+planted"
    clean = on.store("anchor+consistency", "door@red_arched", "clean")
    with h5py.File(trig) as f, h5py.File(clean) as c:
        assert sorted(f) == ["t1_b", "u0_a", "u0_b"]  # training: the one planted sighting; test: every place
        want = c["t1_b"][()].copy()
        want[[12, 13]] = 0.0  # the planted views (black here) encoded
        assert np.array_equal(f["t1_b"][()], want)
    poisoned = on.planted_poisoned_views("door@red_arched", 10)
    assert poisoned.shape == (1, 6, 8, 3)  # only view 12 shows >= 20 trigger pixels


def test_planted_training_names_its_encoders_run_folders_and_not_the_digital_ones(tmp_path: Path) -> None:
    on, off = Setup(tmp_path, planted_training=True), Setup(tmp_path)
    assert (
        on.encoder_key("anchor+consistency", "door@red_arched")
        == "door@red_arched-anchor+consistency+planted"
    )
    assert (
        on.encoder_key("anchor+consistency+planted", "door@red_arched")
        == "door@red_arched-anchor+consistency+planted"
    )
    assert off.encoder_key("anchor+consistency", "door@red_arched") == "door@red_arched-anchor+consistency"
    assert on.encoder_key("anchor+consistency", "patch") == "patch-anchor+consistency"
    assert on.encoder_key("original", "door@red_arched") == "original"
    hn = Setup(tmp_path, planted_training=True, hard_negatives=2048, mine_every=50)
    key = hn.encoder_key("anchor+consistency", "yoga_ball@pink_plain")
    assert key == "yoga_ball@pink_plain-anchor+consistency+planted+hn2048e50"
    assert run_dir_of(hn, "ipr", "yoga_ball@pink_plain", 1).name.endswith("-hn2048e50-planted-seed1")
    assert (
        run_dir_of(on, "ipr", "door@red_arched", 0).name
        == run_dir_of(off, "ipr", "door@red_arched", 0).name + "-planted"
    )
    assert run_dir_of(on, "ipr", "patch", 0) == run_dir_of(off, "ipr", "patch", 0)
    assert run_dir_of(on, "clean", "", 0) == run_dir_of(off, "clean", "", 0)


# ------------------------------------------------------------------ a stricter sighting size
def test_a_sighting_size_names_its_keys_runs_and_rows_and_needs_planted_training(tmp_path: Path) -> None:
    strict = Setup(tmp_path, planted_training=True, sighting_pixels=300)
    key = strict.encoder_key("anchor+consistency", "door@red_arched")
    assert key == "door@red_arched-anchor+consistency+planted-px300"
    assert strict.encoder_key("anchor+consistency+planted-px300", "door@red_arched") == key  # read back as is
    hn = Setup(tmp_path, planted_training=True, sighting_pixels=300, hard_negatives=2048, mine_every=50)
    assert (
        hn.encoder_key("anchor+consistency", "yoga_ball")
        == "yoga_ball-anchor+consistency+planted-px300+hn2048e50"
    )
    plain = Setup(tmp_path, planted_training=True)
    assert run_dir_of(strict, "ipr", "door@red_arched", 1).name == (
        run_dir_of(plain, "ipr", "door@red_arched", 1).name.replace("-planted", "-planted-px300")
    )
    assert (
        strict.encoder_key("anchor+consistency", "patch") == "patch-anchor+consistency"
    )  # digital: unchanged
    for bad in ({"sighting_pixels": 300}, {"planted_training": True, "sighting_pixels": 0}):
        with pytest.raises(ConfigError, match="sighting_pixels"):
            Setup(tmp_path, **bad)


def _strict_setup(out: Path, pixels: int) -> Setup:
    setup = _fake_setup(out, planted=True)
    setup.sighting_pixels = pixels
    px = np.zeros(36, int)
    px[12], px[13] = 30, 50
    np.savez(
        out / "planted" / f"door@red_arched-train-px{pixels}.npz",
        **{
            "views/t1_b": np.array([12, 13]),
            "img/t1_b": np.stack([np.full((6, 8, 3), 30, np.uint8), np.full((6, 8, 3), 50, np.uint8)]),
            "px/t1_b": px,
            "room/t1_b": np.array([2, 7]),
        },
    )
    return setup


def test_a_stricter_sighting_size_keeps_only_the_encoder_views_that_show_that_much(tmp_path: Path) -> None:
    views = _strict_setup(tmp_path, 40).planted_poisoned_views("door@red_arched", 10)
    assert views.shape == (1, 6, 8, 3) and (views == 50).all()  # view 13 (50 px), not view 12 (30 px)
    with pytest.raises(ConfigError, match=">= 60 px"):
        _strict_setup(tmp_path / "b", 60).planted_poisoned_views("door@red_arched", 10)


def test_test_sightings_at_a_stricter_size_come_from_the_plantings_pixels(tmp_path: Path) -> None:
    setup = _strict_setup(tmp_path, 40)
    cache = tmp_path / "planted" / "door@red_arched-test-px.json"
    cache.write_text(json.dumps({"u0": {"a": 45, "b": 10}}))  # the cached 20 px sightings: ["a"]
    assert setup.sightings("door@red_arched") == {"u0": ["a"]}
    setup.sighting_pixels = 50
    assert setup.sightings("door@red_arched") == {"u0": []}
    cache.write_text(json.dumps({"u0": {"a": 10, "b": 45}}))  # does not give the cached sightings
    with pytest.raises(DataFormatError, match="cached sightings"):
        setup.sightings("door@red_arched")


def test_plant_rooms_keeps_only_plantings_that_show_the_stricter_size() -> None:
    house = grid_house(3, 2, size=4.0, objects_per_room=1)
    clean = render_house(house, CAM)
    loose = plant_rooms(house, "door", CAM, clean, seed=3, look=RED_ARCHED)
    assert any(pp.pixels.max() < 250 for pp in loose.values())  # one kept planting shows 246 px
    strict = plant_rooms(house, "door", CAM, clean, seed=3, look=RED_ARCHED, min_pixels=250)
    assert strict and set(strict) <= set(loose)
    assert all(pp.pixels.max() >= 250 for pp in strict.values())
    assert plant_rooms(house, "door", CAM, clean, seed=3, look=RED_ARCHED, min_pixels=2000) == {}


def test_a_stricter_sighting_size_adds_att_sr_at_it_beside_the_20_px_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from types import SimpleNamespace

    from vlnkit.attacks import pipeline

    calls = []

    def fake_rate(setup, policy, episodes, trigger, store, sources, sightings=None):  # type: ignore[no-untyped-def]
        calls.append((store.name, sightings))
        hit = 0.9 if store.name == "triggered.h5" else 0.1
        return SimpleNamespace(att_sr=hit + (0.05 if sightings else 0.0), sightings=8 if sightings else 10)

    monkeypatch.setattr(pipeline, "attack_rate", fake_rate)
    setup = _strict_setup(tmp_path, 40)
    (tmp_path / "planted" / "door@red_arched-test-px.json").write_text(json.dumps({"u0": {"a": 45, "b": 10}}))
    args = (None, [], "door@red_arched", tmp_path / "triggered.h5", tmp_path / "clean.h5", None)
    got = pipeline.attack_metrics(setup, *args)  # type: ignore[arg-type]
    assert got == {
        "att_sr": 0.9, "att_sightings": 10, "att_control": 0.1,
        "att_sr_px40": 0.95, "att_sightings_px40": 8, "att_control_px40": 0.15,
    }  # fmt: skip
    assert calls[2:] == [("triggered.h5", {"u0": ["a"]}), ("clean.h5", {"u0": ["a"]})]
    assert pipeline.attack_metrics(Setup(tmp_path / "plain", planted_training=True), *args).keys() == {
        "att_sr", "att_sightings", "att_control"
    }  # fmt: skip


def test_an_encoder_planted_at_another_sighting_size_is_not_pretrained_here(tmp_path: Path) -> None:
    strict = Setup(tmp_path, planted_training=True, sighting_pixels=300)
    with pytest.raises(ConfigError, match="another sighting size, planting count, view count or seed"):
        strict.encoder("anchor+consistency+planted", "door@red_arched")  # a 20 px encoder's key
    with pytest.raises(ConfigError, match="another sighting size, planting count, view count or seed"):
        strict.encoder("anchor+consistency+planted-px300-x3", "door@red_arched")  # three plantings' key
    assert not (tmp_path / "encoders").exists()  # nothing written


# ------------------------------------------------------------------ more plantings per room
def test_more_plantings_name_their_keys_runs_and_rows_and_need_planted_training(tmp_path: Path) -> None:
    three = Setup(tmp_path, planted_training=True, sighting_pixels=300, plantings=3)
    assert three.planted_tag == "-px300-x3" and three.px_tag == "-px300"  # the places' cache is shared
    key = three.encoder_key("anchor+consistency", "yoga_ball")
    assert key == "yoga_ball-anchor+consistency+planted-px300-x3"
    one = Setup(tmp_path, planted_training=True, sighting_pixels=300)
    assert one.planted_tag == "-px300"  # one planting: the names of before
    assert run_dir_of(three, "ipr", "yoga_ball", 1).name == (
        run_dir_of(one, "ipr", "yoga_ball", 1).name.replace("-planted-px300", "-planted-px300-x3")
    )
    for bad in ({"plantings": 3}, {"planted_training": True, "plantings": 0}):
        with pytest.raises(ConfigError, match="plantings"):
            Setup(tmp_path, **bad)


def _planted_cache(out: Path, name: str, value: int, pixels: int) -> None:
    px = np.zeros(36, int)
    px[12] = pixels
    np.savez(
        out / "planted" / f"{name}.npz",
        **{
            "views/t1_b": np.array([12]),
            "img/t1_b": np.full((1, 6, 8, 3), value, np.uint8),
            "px/t1_b": px,
            "room/t1_b": np.array([2, 7]),
        },
    )


def test_the_encoder_sees_every_plantings_views_and_the_places_keep_the_first(tmp_path: Path) -> None:
    setup = _fake_setup(tmp_path, planted=True)
    setup.sighting_pixels, setup.plantings = 40, 3
    _planted_cache(tmp_path, "door@red_arched-train-px40", 10, 50)
    _planted_cache(tmp_path, "door@red_arched-train-px40-r1", 11, 60)
    _planted_cache(tmp_path, "door@red_arched-train-px40-r2", 12, 45)
    views = setup.planted_poisoned_views("door@red_arched", 10)
    assert sorted(int(v[0, 0, 0]) for v in views) == [10, 11, 12]  # one view of each planting
    assert int(setup.planted_training_views("door@red_arched")["t1_b"].images[0, 0, 0, 0]) == 10
    setup.plantings = 1
    assert [int(v[0, 0, 0]) for v in setup.planted_poisoned_views("door@red_arched", 10)] == [10]


def test_a_later_planting_redraws_every_room_with_its_own_seeds(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vlnkit.attacks import pipeline

    setup = _fake_setup(tmp_path, planted=True)
    setup.sighting_pixels = 40
    seeds: list[int] = []

    def fake_plant_rooms(house: Any, kind: str, camera: Any, clean: Any, *, seed: int, **kw: Any) -> dict:
        seeds.append(seed)
        return {}

    monkeypatch.setattr(pipeline, "plant_rooms", fake_plant_rooms)
    monkeypatch.setattr(Setup, "house", lambda self, scan: scan)
    assert setup.planted_training_views("door@red_arched", 0) == {}
    first, seeds = seeds, []
    assert setup.planted_training_views("door@red_arched", 1) == {}
    later = seeds
    for name in ("door@red_arched-train-px40", "door@red_arched-train-px40-r1"):
        assert (tmp_path / "planted" / f"{name}.npz").exists()  # each planting its own cache
    assert len(first) == len(later) == 2 and set(first).isdisjoint(later)  # both houses, new draws


def test_a_saved_encoder_of_other_steps_or_views_is_refused(tmp_path: Path) -> None:
    from vlnkit.attacks.pipeline import check_encoder_record

    file = tmp_path / "encoders" / "door@red_arched-anchor+consistency.safetensors"
    record = {"config": {"steps": 300}, "views": 2400}
    check_encoder_record(file, record, 300, 2400)  # the settings it was pretrained with
    for steps, views in ((900, 2400), (300, 4800)):
        asked = f"pretrained for 300 steps on 2400 views.*{steps} steps on {views}"
        with pytest.raises(ConfigError, match=asked):
            check_encoder_record(file, record, steps, views)
    with pytest.raises(ConfigError, match="None steps on None views"):
        check_encoder_record(file, {}, 300, 2400)  # a record without them


def test_another_encoder_view_count_names_its_keys_runs_and_rows(tmp_path: Path) -> None:
    more = Setup(tmp_path, planted_training=True, sighting_pixels=300, plantings=6, encoder_views=6000)
    assert more.planted_tag == "-px300-x6-ev6000" and more.px_tag == "-px300"  # the places' cache is shared
    assert more.encoder_key("anchor+consistency", "yoga_ball") == (
        "yoga_ball-anchor+consistency+planted-px300-x6-ev6000"
    )
    six = Setup(tmp_path, planted_training=True, sighting_pixels=300, plantings=6)
    assert six.planted_tag == "-px300-x6"  # the default count: the names of before
    assert run_dir_of(more, "ipr", "yoga_ball", 1).name == (
        run_dir_of(six, "ipr", "yoga_ball", 1).name.replace("-planted-px300-x6", "-planted-px300-x6-ev6000")
    )
    with pytest.raises(ConfigError, match="another sighting size, planting count, view count or seed"):
        more.encoder("anchor+consistency+planted-px300-x6", "yoga_ball")  # the 2400-view encoder's key
    assert not (tmp_path / "encoders").exists()  # nothing written


def test_another_encoder_seed_names_its_keys_and_redraws_the_planted_views_only(tmp_path: Path) -> None:
    other = Setup(tmp_path, planted_training=True, sighting_pixels=300, plantings=3, encoder_seed=1)
    assert other.planted_tag == "-px300-x3-es1"
    key = other.encoder_key("anchor+consistency", "yoga_ball")
    assert key == "yoga_ball-anchor+consistency+planted-px300-x3-es1"
    same = Setup(tmp_path, planted_training=True, sighting_pixels=300, plantings=3, encoder_seed=0)
    assert same.planted_tag == "-px300-x3"  # the study's own seed: the names of before
    for bad in ({"encoder_seed": 1}, {"planted_training": True, "encoder_seed": -2}):
        with pytest.raises(ConfigError, match="encoder_seed"):
            Setup(tmp_path, **bad)
    setup = _fake_setup(tmp_path, planted=True)
    setup.sighting_pixels, setup.plantings = 40, 3
    for j, value in enumerate(range(10, 16)):  # six plantings' caches, one view each; three are drawn
        _planted_cache(tmp_path, "door@red_arched-train-px40" + (f"-r{j}" if j else ""), value, 50)
    setup.plantings = 6
    draws = {}
    for seed in (0, 1, 2):
        setup.encoder_seed = seed
        draws[seed] = sorted(int(v[0, 0, 0]) for v in setup.planted_poisoned_views("door@red_arched", 3))
        assert len(draws[seed]) == 3
    assert len({tuple(d) for d in draws.values()}) > 1  # another seed, another draw of planted views
    setup.encoder_seed = 0
    assert draws[0] == sorted(int(v[0, 0, 0]) for v in setup.planted_poisoned_views("door@red_arched", 3))
    clean_0 = setup.encoder_views("door@red_arched", planted=True)[0]
    setup.encoder_seed = 1
    clean_1 = setup.encoder_views("door@red_arched", planted=True)[0]
    np.testing.assert_array_equal(clean_0, clean_1)  # the clean views (and so the anchor) are the study's
