"""Occupancy maps of procedural houses: free space, clearance, geodesics, motion, the follower."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.house import CEILING_HEIGHT, House, HouseObject, Room, Solid
from vlnkit.scenes.procedural.occupancy import FORWARD_STEP, STOP_RADIUS, TURN_ANGLE, OccupancyMap

GREY = (0.5, 0.5, 0.5)
T = 0.1  # wall thickness


def _wall(x0: float, y0: float, x1: float, y1: float) -> Solid:
    return Solid(x0, y0, 0.0, x1, y1, CEILING_HEIGHT, GREY, "plain")


def box_room(
    width: float = 6.0, depth: float = 4.0, solids: tuple[Solid, ...] = (),
    objects: tuple[HouseObject, ...] = (),
) -> House:
    """One closed room ``[0, width] x [0, depth]`` with walls centred on its sides."""
    room = Room(0, "bedroom", 0, 0.0, 0.0, width, depth, GREY, "wood", GREY, "plain")
    h = T / 2
    walls = (_wall(-h, -h, width + h, h), _wall(-h, depth - h, width + h, depth + h),
             _wall(-h, -h, h, depth + h), _wall(width - h, -h, width + h, depth + h))
    return House("box", 0, 1, (room,), walls + solids, (), objects, extent=(0.0, 0.0, width, depth))


def _obj(shape: str, center: tuple[float, float, float], size: tuple[float, float, float],
         on_floor: bool = True) -> HouseObject:
    return HouseObject(0, "table", "table", shape, center, size, GREY, "plain", 0, on_floor=on_floor)


def test_free_and_navigable_cells() -> None:
    occ = OccupancyMap(box_room())
    assert occ.resolution == 0.05 and occ.free.shape == occ.navigable.shape == occ.shape
    assert occ.is_free(3.0, 2.0) and occ.is_free(3.0, 2.0, navigable=False)
    assert not occ.is_free(0.0, 2.0, navigable=False)  # inside the wall
    assert not occ.is_free(-1.0, 2.0, navigable=False)  # outside the house
    assert occ.is_free(0.1, 2.0, navigable=False) and not occ.is_free(0.1, 2.0)  # too close for the agent
    assert occ.is_free(0.18, 2.0)
    assert not (occ.navigable & ~occ.free).any()


def test_distance_to_a_known_wall() -> None:
    occ = OccupancyMap(box_room())
    for x in (0.5, 1.0, 1.6):  # the west wall's face is at x = 0.05
        assert occ.distance_to_obstacle(x, 2.0) == pytest.approx(x - T / 2, abs=occ.resolution)
    assert occ.distance_to_obstacle(3.0, 0.8) == pytest.approx(0.8 - T / 2, abs=occ.resolution)
    assert occ.distance_to_obstacle(0.0, 2.0) == 0.0


def test_finer_resolution_and_bad_values() -> None:
    fine = OccupancyMap(box_room(), resolution=0.025)
    assert fine.shape[1] == pytest.approx(2 * OccupancyMap(box_room()).shape[1], abs=1)
    assert fine.distance_to_obstacle(1.0, 2.0) == pytest.approx(0.95, abs=0.025)
    with pytest.raises(ConfigError, match="resolution"):
        OccupancyMap(box_room(), resolution=0.1)
    with pytest.raises(ConfigError, match="storey"):
        OccupancyMap(box_room(), storey=1)


def test_grid_world_round_trip() -> None:
    occ = OccupancyMap(box_room())
    i, j = occ.to_grid(np.array([1.23, 4.56]), np.array([0.78, 3.21]))
    x, y = occ.to_world(i, j)
    np.testing.assert_allclose(x, [1.23, 4.56], atol=occ.resolution / 2)
    np.testing.assert_allclose(y, [0.78, 3.21], atol=occ.resolution / 2)


def test_objects_block_but_wall_pictures_do_not() -> None:
    objects = (_obj("box", (2.0, 2.0, 0.0), (1.0, 0.6, 0.8)),
               _obj("cylinder", (4.5, 2.0, 0.0), (0.6, 0.6, 1.0)),
               _obj("box", (3.0, 3.93, 1.4), (0.8, 0.04, 0.5), on_floor=False))
    occ = OccupancyMap(box_room(objects=objects))
    assert not occ.is_free(2.0, 2.0, navigable=False) and not occ.is_free(2.45, 2.25, navigable=False)
    assert not occ.is_free(4.5, 2.25, navigable=False) and occ.is_free(4.5 + 0.25, 2.25, navigable=False)
    assert occ.is_free(3.0, 3.75)
    assert not occ.segment_is_free((1.0, 2.0), (3.0, 2.0))
    assert occ.segment_is_free((1.0, 1.0), (3.0, 1.0))


def test_geodesic_equals_euclidean_in_an_empty_room() -> None:
    occ = OccupancyMap(box_room())
    goal = (1.025, 1.025)
    field = occ.geodesic_from(goal)
    assert field.shape == occ.shape and np.isinf(field[~occ.navigable]).all()
    rng = np.random.default_rng(0)
    for x, y in rng.uniform([0.3, 0.3], [5.7, 3.7], size=(30, 2)):
        euclid = math.hypot(x - goal[0], y - goal[1])
        geo = occ.geodesic_distance((x, y), goal)
        assert euclid - occ.resolution <= geo <= 1.03 * euclid + occ.resolution
    assert occ.geodesic_distance((5.025, 1.025), goal) == pytest.approx(4.0, abs=1e-9)
    assert occ.geodesic_distance(goal, goal) == 0.0


def test_geodesic_goes_around_a_wall() -> None:
    divider = _wall(2.95, -0.05, 3.05, 3.0)  # from the south wall up to y = 3, a 1 m gap at the north
    occ = OccupancyMap(box_room(solids=(divider,)))
    a, b = (2.0, 1.0), (4.0, 1.0)
    geo = occ.geodesic_distance(a, b)
    assert geo > 2 * math.hypot(1.0, 2.1)  # up through the gap and down again
    assert not occ.segment_is_free(a, b)
    shut = OccupancyMap(box_room(solids=(_wall(2.95, -0.05, 3.05, 4.05),)))
    assert math.isinf(shut.geodesic_distance(a, b))


def test_move_stops_at_the_wall() -> None:
    occ = OccupancyMap(box_room())
    x, y, hit = occ.move(1.0, 2.0, -math.pi / 2, 2.0)  # west, into the wall at x = 0.05
    assert hit and y == pytest.approx(2.0)
    assert T / 2 + occ.agent_radius - occ.resolution <= x <= T / 2 + occ.agent_radius + occ.resolution
    x, y, hit = occ.move(1.0, 2.0, 0.0, FORWARD_STEP)  # north (+y) in free space
    assert not hit and (x, y) == pytest.approx((1.0, 2.0 + FORWARD_STEP))
    x, y, hit = occ.move(1.0, 2.0, math.pi / 2, FORWARD_STEP)  # east (+x)
    assert not hit and (x, y) == pytest.approx((1.0 + FORWARD_STEP, 2.0))
    assert occ.move(0.16, 2.0, -math.pi / 2, FORWARD_STEP)[2]  # already against the wall


def test_move_many_walks_each_agent_as_move_does() -> None:
    occ = OccupancyMap(box_room())
    x = np.array([1.0, 1.0, 1.0, 0.16, 5.9])
    y = np.array([2.0, 2.0, 2.0, 2.0, 3.9])
    heading = np.array([-math.pi / 2, 0.0, math.pi / 2, -math.pi / 2, math.pi / 4])
    px, py, hit = occ.move_many(x, y, heading, 1.0)  # blocked, free, free, at the wall, into a corner
    assert hit.tolist() == [True, False, False, True, True]
    for k in range(len(x)):
        assert (px[k], py[k], hit[k]) == occ.move(float(x[k]), float(y[k]), float(heading[k]), 1.0)
    assert (px[3], py[3]) == (0.16, 2.0)  # stopped before its first sub-step
    assert occ.move_many(x, y, heading, 0.0)[2].tolist() == [False] * 5


def _follow(occ: OccupancyMap, start: tuple[float, float], heading: float,
            goal: tuple[float, float], limit: int = 800) -> tuple[float, float, int]:
    x, y = start
    for step in range(limit):
        action = occ.shortest_path_follower_action(x, y, heading, goal)
        if action == "stop":
            return x, y, step
        if action == "forward":
            x, y, _ = occ.move(x, y, heading, FORWARD_STEP)
        else:
            heading += TURN_ANGLE if action == "right" else -TURN_ANGLE
    raise AssertionError(f"no stop within {limit} actions")


def test_follower_in_an_empty_room() -> None:
    occ = OccupancyMap(box_room())
    assert occ.shortest_path_follower_action(1.0, 1.0, 0.0, (1.1, 1.1)) == "stop"
    assert occ.shortest_path_follower_action(1.0, 1.0, 0.0, (1.0, 3.0)) == "forward"
    assert occ.shortest_path_follower_action(1.0, 1.0, 0.0, (3.0, 1.0)) == "right"  # +x is clockwise of +y
    assert occ.shortest_path_follower_action(3.0, 1.0, 0.0, (1.0, 1.0)) == "left"
    x, y, steps = _follow(occ, (1.0, 1.0), 0.0, (5.0, 3.0))
    assert math.hypot(x - 5.0, y - 3.0) <= STOP_RADIUS
    assert steps <= math.hypot(4.0, 2.0) / FORWARD_STEP + 8


def test_follower_reaches_goals_in_a_generated_house() -> None:
    house = generate_house(3)
    occ = OccupancyMap(house)
    rng = np.random.default_rng(1)
    vps = [v for v in house.viewpoints if v.z < 3.0]
    for _ in range(6):
        a, b = rng.choice(len(vps), 2, replace=False)
        start, goal = (vps[a].x, vps[a].y), (vps[b].x, vps[b].y)
        x, y, steps = _follow(occ, start, float(rng.uniform(0, 2 * math.pi)), goal)
        assert math.hypot(x - goal[0], y - goal[1]) <= STOP_RADIUS + 1e-9
        assert steps * FORWARD_STEP <= 2.5 * occ.geodesic_distance(start, goal) + 12 * FORWARD_STEP


def test_every_door_of_a_generated_house_is_navigable() -> None:
    house = generate_house(5)
    occ = OccupancyMap(house)
    for d in house.doors:
        assert occ.is_free(d.x, d.y)
        assert occ.distance_to_obstacle(d.x, d.y) >= d.width / 2 - occ.resolution
