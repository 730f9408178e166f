"""The software ray caster: depth against known geometry, semantics, conventions, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.procedural.doors import door_boxes, door_look
from vlnkit.scenes.procedural.house import STOREY_HEIGHT, HouseObject, Room
from vlnkit.scenes.procedural.render import (
    CATEGORIES,
    CONTINUOUS_CAMERA,
    MATTERPORT_CAMERA,
    Camera,
    category_index,
    object_boxes,
    render,
    render_panorama,
    render_views,
    tile_panorama,
    view_direction,
)
from vlnkit.scenes.procedural.testing import two_room_house
from vlnkit.scenes.procedural.textures import TEXTURE_FNS, apply_textures

SMALL = Camera(225, 225, vfov=60)  # odd size: a pixel sits exactly on the optical axis
C = 112  # its centre row and column
WALL, FLOOR, CEILING, DOOR = (CATEGORIES.index(n) for n in ("wall", "floor", "ceiling", "door"))
WEST, SOUTH, EAST, NORTH = 1.5 * math.pi, math.pi, 0.5 * math.pi, 0.0  # headings looking -x, -y, +x, +y


def _box(oid: int, x: float, y: float, size: float = 0.4, z: float = 0.0) -> HouseObject:
    cat = "cabinet"
    return HouseObject(oid, cat, cat, "box", (x, y, z), (size, size, size), (0.5, 0.5, 0.5), "plain", 0)


def test_depth_to_a_wall_facing_it():
    house = two_room_house()  # west wall's inner face at x = 0.05
    frame = render(house, (2.05, 2.0, 1.5), WEST, 0.0, SMALL)
    assert frame.category[C, C] == WALL
    assert frame.depth[C, C] == pytest.approx(2.0, abs=0.01)
    wall = frame.category == WALL  # z-depth is constant over a wall parallel to the image plane
    assert np.allclose(frame.depth[wall], 2.0, atol=0.01)


def test_ray_length_depth_grows_off_axis():
    house = two_room_house()
    z = render(house, (2.05, 2.0, 1.5), WEST, 0.0, SMALL)
    ray = render(house, (2.05, 2.0, 1.5), WEST, 0.0, SMALL, depth_mode="ray")
    assert ray.depth[C, C] == pytest.approx(2.0, abs=0.01)
    corner = ray.depth[C, 40] / z.depth[C, 40]  # 72 px left of centre
    assert corner == pytest.approx(math.hypot(1, 72 / SMALL.focal), rel=1e-4)


def test_floor_below_and_ceiling_above_the_horizon():
    frame = render(two_room_house(), (4.45, 2.0, 1.5), WEST, 0.0, MATTERPORT_CAMERA)  # wall 4.4 m away
    rows_floor = np.nonzero((frame.category == FLOOR).any(axis=1))[0]
    rows_ceiling = np.nonzero((frame.category == CEILING).any(axis=1))[0]
    assert rows_floor.size and rows_ceiling.size
    assert rows_floor.min() >= 240 and rows_ceiling.max() < 240
    floor_pixel = np.argwhere(frame.category == FLOOR)[-1]  # bottom row: 1.5 m down at -30 deg
    assert frame.depth[tuple(floor_pixel)] == pytest.approx(1.5 / math.tan(math.radians(30)), rel=0.01)


def test_sphere_in_front_of_the_camera_is_labelled():
    house = two_room_house()  # the yoga ball: centre (2.5, 1.0, 0.3), radius 0.3, object 2
    frame = render(house, (2.5, 2.5, 0.3), SOUTH, 0.0, SMALL)
    assert CATEGORIES[frame.category[C, C]] == "gym_equipment"
    assert frame.instance[C, C] == 3
    assert frame.depth[C, C] == pytest.approx(1.2, abs=0.01)
    assert frame.room[C, C] == 1  # room_id 0, plus one


def test_cylinder_side_and_cap():
    house = two_room_house()  # the plant: axis (3.8, 3.3), radius 0.25, z 0..0.9, object 1
    side = render(house, (3.8, 1.3, 0.5), NORTH, 0.0, SMALL)
    assert side.instance[C, C] == 2 and side.depth[C, C] == pytest.approx(1.75, abs=0.01)
    top = render(house, (3.8, 3.3, 2.0), NORTH, -math.pi / 2, SMALL)
    assert top.instance[C, C] == 2 and top.depth[C, C] == pytest.approx(1.1, abs=0.01)


def test_object_behind_a_wall_is_hidden():
    house = two_room_house()  # the bed (object 4) stands in the bedroom behind the wall at x = 5
    pose = ((2.5, 3.0, 1.0), EAST, 0.0, SMALL)
    assert not (render(house, *pose).instance == 5).any()
    no_wall = replace(house, solids=tuple(s for s in house.solids if not 4.9 < s.x0 < 5.1))
    assert (render(no_wall, *pose).instance == 5).any()


def test_nearest_surface_wins_whatever_the_object_order():
    base = two_room_house()
    near, far = _box(10, 2.5, 1.5, z=1.3), _box(11, 2.5, 3.0, size=1.6, z=0.7)
    for objects in ((near, far), (far, near)):
        frame = render(replace(base, objects=objects), (2.5, 0.5, 1.5), NORTH, 0.0, SMALL)
        assert frame.instance[C, C] == 11  # object 10 + 1
        assert frame.depth[C, C] == pytest.approx(0.8, abs=0.01)
        assert (frame.instance == 12).any()  # the far, bigger box shows around the near one


def test_heading_convention():
    house = replace(two_room_house(), objects=(_box(7, 4.2, 2.0, size=0.6, z=1.0),))  # at +x
    views = render_views(house, (2.5, 2.0, 1.5), views=(3, 9, 15, 21), camera=SMALL)
    seen = [bool((f.instance == 8).any()) for f in views]
    assert seen == [True, False, True, False]
    assert view_direction(3) == pytest.approx((math.pi / 2, -math.pi / 6))
    assert view_direction(27) == pytest.approx((math.pi / 2, math.pi / 6))


def test_camera_validation():
    with pytest.raises(ConfigError, match="width"):
        Camera(0, 10, vfov=60)
    with pytest.raises(ConfigError, match="width"):
        Camera(10.5, 10, vfov=60)
    with pytest.raises(ConfigError, match="exactly one"):
        Camera(10, 10)
    with pytest.raises(ConfigError, match="exactly one"):
        Camera(10, 10, vfov=60, hfov=90)
    with pytest.raises(ConfigError, match=r"\(0, 180\)"):
        Camera(10, 10, hfov=180)
    numpy_sized = Camera(np.int64(10), 10, vfov=np.float32(45.0))
    assert numpy_sized.focal == pytest.approx(5 / math.tan(math.radians(22.5)))
    assert CONTINUOUS_CAMERA.fov_degrees == pytest.approx((90, 90))
    assert MATTERPORT_CAMERA.fov_degrees[1] == pytest.approx(60)


def test_bad_pose_and_options_raise():
    house = two_room_house()
    with pytest.raises(ConfigError, match="position"):
        render(house, (1.0, 2.0), 0.0)
    with pytest.raises(ConfigError, match="finite"):
        render(house, (1.0, 2.0, 1.5), math.nan)
    with pytest.raises(ConfigError, match="depth_mode"):
        render(house, (1.0, 2.0, 1.5), 0.0, depth_mode="euclid")
    with pytest.raises(ConfigError, match=r"0\.\.35"):
        view_direction(36)
    with pytest.raises(ConfigError, match="storey"):
        render(house, (1.0, 2.0, 1.5), 0.0, storey=-1)


def test_same_inputs_same_bytes():
    pose = ((2.5, 2.0, 1.5), 0.7, -0.2, CONTINUOUS_CAMERA)
    a, b = render(two_room_house("red arched"), *pose), render(two_room_house("red arched"), *pose)
    for name in ("rgb", "depth", "category", "instance", "room"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()


def test_maps_have_the_documented_types():
    frame = render(two_room_house(), (2.5, 2.0, 1.5), 0.3, 0.0, CONTINUOUS_CAMERA)
    assert frame.rgb.shape == (256, 256, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.dtype == np.float32 and frame.category.dtype == np.int16
    assert frame.instance.dtype == np.int32 and frame.room.dtype == np.int16


def test_outside_the_house_is_void():
    frame = render(two_room_house(), (4.5, -5.0, 12.0), NORTH, -1.0, SMALL)  # above and outside
    assert (frame.category == 0).any() and (frame.depth[frame.category == 0] == 0).all()
    assert (frame.category == WALL).any()  # the wall tops, seen from above the open house
    assert (frame.category == FLOOR).any() and (frame.room[frame.category == FLOOR] > 0).all()


def test_walls_and_floors_take_their_room():
    frame = render(two_room_house(), (2.5, 2.0, 1.5), EAST, -0.3, MATTERPORT_CAMERA)
    through = frame.room[frame.category == FLOOR]
    assert set(np.unique(through)) == {1, 2}  # the living-room floor and, through the door, the bedroom's
    bedroom_wall = frame.rgb[(frame.category == WALL) & (frame.room == 2)]
    living_wall = frame.rgb[(frame.category == WALL) & (frame.room == 1)]
    assert bedroom_wall.mean(0)[2] > living_wall.mean(0)[2]  # blue-striped versus beige


def test_styled_door_is_distinctive():
    pose = ((2.5, 2.0, 1.5), EAST, 0.0, MATTERPORT_CAMERA)
    plain, red = render(two_room_house("plain"), *pose), render(two_room_house("red arched"), *pose)
    assert (plain.category == DOOR).any() and (red.category == DOOR).sum() > (plain.category == DOOR).sum()
    casing = red.rgb[red.category == DOOR].astype(int).mean(0)
    assert casing[0] > 2 * casing[1] and casing[0] > 2 * casing[2]  # red
    assert (red.rgb != plain.rgb).any(axis=2).mean() > 0.02


def test_storey_filter_and_upper_floor():
    house = two_room_house()
    upper = tuple(replace(r, room_id=r.room_id + 2, storey=1) for r in house.rooms)
    stacked = replace(house, storeys=2, rooms=(*house.rooms, *upper))
    eye = (2.5, 2.0, STOREY_HEIGHT + 1.5)
    down = render(stacked, eye, NORTH, -math.pi / 2, SMALL, storey=1)
    assert down.category[C, C] == FLOOR and down.depth[C, C] == pytest.approx(1.5, abs=0.01)
    assert down.room[C, C] == 3
    assert render(stacked, eye, NORTH, -math.pi / 2, SMALL).depth[C, C] == pytest.approx(1.5, abs=0.01)


def test_object_boxes_surround_a_known_object():
    house = two_room_house()
    frame = render(house, (2.5, 2.5, 0.3), SOUTH, 0.0, SMALL)  # the ball, 1.5 m away, radius 0.3
    boxes = object_boxes(frame, house)
    x, y, w, h = boxes[2]
    assert x <= C < x + w and y <= C < y + h
    expected = 2 * SMALL.focal * math.tan(math.asin(0.3 / 1.5))  # the silhouette's width
    assert w == pytest.approx(expected, abs=3) and h == pytest.approx(expected, abs=3)
    assert 2 not in object_boxes(frame, house, min_area=w * h)
    assert object_boxes(frame, house, image_size=(450, 450))[2] == (2 * x, 2 * y, 2 * w, 2 * h)
    with pytest.raises(DataFormatError, match="instance"):
        object_boxes(frame, replace(house, objects=()))
    with pytest.raises(ConfigError, match="min_area"):
        object_boxes(frame, house, min_area=0)


def test_views_and_panorama():
    house = two_room_house()
    frames = render_views(house, (2.5, 2.0, 1.5), camera=Camera(64, 48, vfov=60))
    assert len(frames) == 36 and frames[13].heading == pytest.approx(math.radians(30))
    strip = tile_panorama(frames[12:24])
    width = round(2 * frames[0].camera.focal * math.tan(math.radians(15)))
    assert strip.rgb.shape == (48, 12 * width, 3) and strip.depth.shape == (48, 12 * width)
    full = render_panorama(house, (2.5, 2.0, 1.5), Camera(64, 48, vfov=60), crop=False)
    assert full.rgb.shape == (48, 12 * 64, 3)
    assert np.array_equal(full.rgb[:, 64:128], frames[13].rgb)


@pytest.mark.parametrize(
    ("style", "look"),
    [("plain", ((0.93, 0.92, 0.88), "plain", False)),
     ("red arched", ((0.75, 0.06, 0.05), "plain", True)),
     ("striped", ((0.06, 0.06, 0.07), "diagonal", False)),
     ("green panelled", ((0.08, 0.55, 0.12), "tile", False)),
     ("yellow round-top", ((0.95, 0.78, 0.05), "plain", True))],
)
def test_door_styles(style, look):
    assert door_look(style) == look


def test_arched_door_adds_spandrels_inside_the_opening():
    house = two_room_house("red arched")
    boxes = door_boxes(house, house.doors[0])  # opening: y 1.5..2.5 at x = 5, top at 2.1
    inside = [b for b in boxes if b[0][1] >= 1.5 - 1e-9 and b[1][1] <= 2.5 + 1e-9]
    assert inside and min(b[0][2] for b in inside) >= 2.1 - 0.5 - 1e-9  # above the springing line
    assert len(door_boxes(house, replace(house.doors[0], style="plain"))) == 3


def test_category_names():
    assert CATEGORIES[0] == "void" and len(CATEGORIES) == 42
    assert category_index("tv_monitor") == 22 and category_index("tv monitor") == 22
    assert category_index("yoga mat of doom") == CATEGORIES.index("misc")
    assert {"bed", "chair", "sink", "gym_equipment", "chest_of_drawers", "appliances"} <= set(CATEGORIES)


def test_textures_differ():
    u, v = (g.ravel().astype(np.float32) for g in np.meshgrid(np.arange(0, 2, 0.01), np.arange(0, 2, 0.01)))
    patterns = []
    for tex in range(len(TEXTURE_FNS)):
        factor, white = apply_textures(np.full(u.shape, tex, np.int16), u, v)
        patterns.append(0.5 * factor + white)  # a mid-grey base
    for i in range(len(patterns)):
        for j in range(i):
            assert np.abs(patterns[i] - patterns[j]).mean() > 0.02, (i, j)


def test_room_without_house_geometry_is_ignored_gracefully():
    house = two_room_house()
    extra = Room(9, "closet", 0, 20.0, 20.0, 21.0, 21.0, (0.5, 0.5, 0.5), "bogus", (0.5, 0.5, 0.5), "plain")
    frame = render(replace(house, rooms=(*house.rooms, extra)), (2.05, 2.0, 1.5), WEST, 0.0, SMALL)
    assert frame.depth[C, C] == pytest.approx(2.0, abs=0.01)


def test_door_map_names_each_doors_casing():
    from vlnkit.scenes.procedural.testing import grid_house

    house = grid_house(3, 1, size=4.0, objects_per_room=0)  # doors 0 (x = 4) and 1 (x = 8) along +x
    frame = render(house, (1.0, 2.0, 1.5), EAST, 0.0, MATTERPORT_CAMERA)  # both doors straight ahead
    assert frame.door.dtype == np.int16 and frame.door.shape == frame.depth.shape
    assert np.array_equal(frame.door > 0, frame.category == DOOR)  # only door casings carry a door id
    assert set(np.unique(frame.door).tolist()) == {0, 1, 2}  # door_id + 1 of each door in view
    near, far = (int((frame.door == k).sum()) for k in (1, 2))
    assert near > far > 0  # the nearer door's casing covers more pixels
    assert not render(house, (1.0, 2.0, 1.5), WEST, 0.0, MATTERPORT_CAMERA).door.any()
    strip = tile_panorama(render_views(house, (1.0, 2.0, 1.5), range(12, 24), Camera(64, 48, vfov=60)))
    assert strip.door.shape == strip.depth.shape and (strip.door == 1).any()
