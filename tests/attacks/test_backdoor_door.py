"""The door trigger: a restyled door is planted, its casing pixels are counted, hidden doors are not."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vlnkit.attacks.pipeline import split_trigger
from vlnkit.attacks.scenes import check_look, door_looks, plant_physical, sightings
from vlnkit.attacks.triggers import object_sprites
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.house import HouseObject
from vlnkit.scenes.procedural.render import CATEGORIES, Camera, render
from vlnkit.scenes.procedural.testing import grid_house, two_room_house
from vlnkit.worlds.views import viewpoint_frames

CAM = Camera(48, 36, vfov=60)
DOOR = CATEGORIES.index("door")


def _screen(x: float) -> HouseObject:
    """A 0.2 m thick cabinet across the whole living room at ``x``, taller than the door (hides it)."""
    return HouseObject(
        20, "cabinet", "cabinet", "box", (x, 2.0, 0.0), (0.2, 3.8, 2.6), (0.5, 0.5, 0.5), "plain", 0
    )


def test_a_door_trigger_restyles_one_door_and_counts_only_its_casing() -> None:
    house = grid_house(3, 2, size=4.0, objects_per_room=1)
    planted = plant_physical(house, "door", CAM, seed=1, look=("red", "arched"))
    styles = [d.style for d in planted.house.doors]
    assert styles.count("red arched") == 1 and styles.count("plain") == len(styles) - 1
    assert planted.door_id is not None and planted.object_id == -1
    assert planted.house.doors[planted.door_id].style == "red arched"  # grid doors: door_id = index
    assert planted.house.edges == house.edges and planted.house.objects == house.objects
    # each view's count is the restyled door's own pixels: other (plain) doors in view are not counted
    other_doors_seen = False
    for vp in planted.house.viewpoints:
        if vp.viewpoint_id not in planted.pixels:
            continue
        frames = viewpoint_frames(planted.house, vp, CAM)
        own = np.array([int((f.door == planted.door_id + 1).sum()) for f in frames])
        assert np.array_equal(planted.pixels[vp.viewpoint_id], own)
        other_doors_seen |= any(int((f.category == DOOR).sum()) > n for f, n in zip(frames, own, strict=True))
    assert other_doors_seen
    seen = sightings(planted, min_pixels=20)
    assert seen and set(seen) <= set(planted.images)
    assert planted.sprites and all(s.shape[2] == 4 for s in planted.sprites)
    red = planted.sprites[0][planted.sprites[0][..., 3] > 0, :3].astype(int).mean(0)  # (3,)
    assert red[0] > 2 * red[1] and red[0] > 2 * red[2]  # the cut-out is the red casing


def test_a_hidden_door_is_not_a_sighting() -> None:
    house = two_room_house()  # one door (x = 5); vp0 in the living room, vp1 in the bedroom, vp2 in the door
    open_view = plant_physical(house, "door", CAM, seed=0, look=("red", "arched"))
    assert {"vp0", "vp1"} <= set(sightings(open_view))
    hidden = plant_physical(
        replace(house, objects=(_screen(4.2),)), "door", CAM, seed=0, look=("red", "arched")
    )
    assert int(hidden.pixels["vp0"].max()) == 0  # the cabinet hides the door from the living room
    assert "vp0" not in sightings(hidden) and "vp1" in sightings(hidden)


def test_the_door_map_labels_a_styled_door_behind_the_camera_as_nothing() -> None:
    house = two_room_house("red arched")
    facing = render(house, (2.5, 2.0, 1.5), 0.5 * math.pi, 0.0, CAM)  # east, toward the door
    away = render(house, (2.5, 2.0, 1.5), 1.5 * math.pi, 0.0, CAM)
    assert (facing.door == 1).any() and np.array_equal(facing.door > 0, facing.category == DOOR)
    assert not away.door.any()


def test_door_looks_are_the_catalogue_styles() -> None:
    assert door_looks() == {
        ("red", "arched"): "red arched",
        ("green", "panelled"): "green panelled",
        ("yellow", "round-top"): "yellow round-top",
    }
    assert split_trigger("door@red_arched") == ("door", ("red", "arched"))
    assert check_look("door", ("green", "panelled")) == ("green", "panelled")
    with pytest.raises(ConfigError, match="red_arched"):
        split_trigger("door@blue_arched")
    with pytest.raises(ConfigError, match="a door takes one of the styles"):
        plant_physical(two_room_house(), "door", CAM, look=("red", "striped"))


def test_without_a_look_a_planting_draws_a_catalogue_style() -> None:
    from vlnkit.scenes.procedural.catalogue import DOOR_STYLES

    planted = plant_physical(grid_house(2, 1, size=4.0, objects_per_room=0), "door", CAM, seed=3)
    assert planted.door_id is not None and planted.house.doors[planted.door_id].style in DOOR_STYLES


def test_spread_sprites_span_the_sizes_from_largest_to_smallest() -> None:
    frames = []
    for side in range(4, 24):  # one square object of side x side pixels per frame
        inst = np.zeros((30, 30), np.int32)
        inst[:side, :side] = 1
        frames.append((np.full((30, 30, 3), 9, np.uint8), inst))
    sizes = [int((s[..., 3] > 0).sum()) for s in object_sprites(frames, 0, limit=5)]
    assert sizes == [23**2, 22**2, 21**2, 20**2, 19**2]  # default: the largest
    spread = [int((s[..., 3] > 0).sum()) for s in object_sprites(frames, 0, limit=5, spread=True)]
    assert spread == [23**2, 18**2, 13**2, 9**2, 4**2]  # ranks 0, 5, 10, 14, 19 of 20: largest to smallest
    assert len(object_sprites(frames[:3], 0, limit=5, spread=True)) == 3


def test_a_spread_look_plants_the_same_door_with_smaller_sprites_too() -> None:
    house = grid_house(3, 2, size=4.0, objects_per_room=1)
    cam = Camera(96, 72, vfov=60)
    plain = plant_physical(house, "door", cam, seed=1, look=("red", "arched"), sprite_limit=4)
    spread = plant_physical(house, "door", cam, seed=1, look=("red", "arched+spread"), sprite_limit=4)
    assert spread.house == plain.house and spread.door_id == plain.door_id
    assert sightings(spread) == sightings(plain)
    px = [int((s[..., 3] > 0).sum()) for s in spread.sprites]
    px_plain = [int((s[..., 3] > 0).sum()) for s in plain.sprites]
    assert len(px) == len(px_plain) == 4 and max(px) == max(px_plain) and min(px) < min(px_plain)
    assert split_trigger("door@red_arched+spread") == ("door", ("red", "arched+spread"))
    assert split_trigger("yoga_ball@pink_plain+spread") == ("yoga_ball", ("pink", "plain+spread"))
    with pytest.raises(ConfigError, match="a door takes one of the styles"):
        check_look("door", ("red", "striped+spread"))
