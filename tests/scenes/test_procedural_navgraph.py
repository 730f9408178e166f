"""The nav-graph of procedural houses and its Matterport connectivity records."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from vlnkit.scenes import Scenes, write_connectivity
from vlnkit.scenes.procedural.generator import GeneratorConfig, generate_house
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, STOREY_HEIGHT, House
from vlnkit.scenes.procedural.navgraph import (
    NavGraphConfig,
    build_navgraph,
    house_connectivity_records,
    storey_maps,
    viewpoint_id,
)

TWO = GeneratorConfig(second_storey_prob=1.0)


@pytest.fixture(scope="module")
def houses() -> list[House]:
    return [generate_house(seed) for seed in range(6)] + [generate_house(seed, TWO) for seed in (0, 7)]


def _storey(z: float) -> int:
    return round((z - CAMERA_HEIGHT) / STOREY_HEIGHT)


def test_a_viewpoint_in_every_room_and_every_doorway(houses: list[House]) -> None:
    for house in houses:
        assert {r.room_id for r in house.rooms} <= {v.room_id for v in house.viewpoints}
        at_door = {v.at_door: v for v in house.viewpoints if v.at_door is not None}
        assert set(at_door) == {d.door_id for d in house.doors}
        for d in house.doors:
            v = at_door[d.door_id]
            assert (v.x, v.y, _storey(v.z)) == (d.x, d.y, d.storey)
            assert v.room_id in d.rooms


def test_viewpoints_stand_on_navigable_floor_at_camera_height(houses: list[House]) -> None:
    for house in houses:
        maps = storey_maps(house)
        for v in house.viewpoints:
            storey = _storey(v.z)
            assert v.z == pytest.approx(storey * STOREY_HEIGHT + CAMERA_HEIGHT)
            assert maps[storey].is_free(v.x, v.y)
            room = next(r for r in house.rooms if r.room_id == v.room_id)
            assert room.storey == storey


def test_viewpoints_are_about_two_metres_apart(houses: list[House]) -> None:
    for house in houses[:6]:
        pos = house.viewpoint_positions()
        gaps = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
        np.fill_diagonal(gaps, np.inf)
        nearest = gaps.min(axis=1)
        assert 0.7 <= np.median(nearest) <= 2.6
        area = sum((r.x1 - r.x0) * (r.y1 - r.y0) for r in house.rooms)
        assert area / 8 <= len(pos) <= area / 1.5


def test_edges_are_short_and_walkable(houses: list[House]) -> None:
    for house in houses:
        maps = storey_maps(house)
        pos = house.viewpoint_positions()
        assert house.edges == tuple(sorted(set(house.edges)))
        for i, j in house.edges:
            assert i < j
            assert np.linalg.norm(pos[i] - pos[j]) <= 5.0 + 1e-9
            if pos[i, 2] == pos[j, 2]:
                assert maps[_storey(pos[i, 2])].segment_is_free(tuple(pos[i, :2]), tuple(pos[j, :2]))


def test_graph_is_connected(houses: list[House]) -> None:
    for house in houses:
        n = len(house.viewpoints)
        e = np.array(house.edges)
        graph = csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        assert connected_components(graph, directed=False)[0] == 1


def test_viewpoint_ids_are_32_hex_and_deterministic(houses: list[House]) -> None:
    house = houses[0]
    ids = [v.viewpoint_id for v in house.viewpoints]
    assert all(re.fullmatch(r"[0-9a-f]{32}", i) for i in ids)
    assert len(set(ids)) == len(ids)
    assert ids == [viewpoint_id(house.scan, k) for k in range(len(ids))]
    assert viewpoint_id("proc00001", 0) != viewpoint_id("proc00002", 0)


def test_rebuilding_gives_the_same_graph(houses: list[House]) -> None:
    house = houses[1]
    again = build_navgraph(house)
    assert again.viewpoints == house.viewpoints and again.edges == house.edges
    sparse = build_navgraph(house, NavGraphConfig(spacing=3.0, max_edge=3.0))
    assert len(sparse.viewpoints) < len(house.viewpoints)
    pos = sparse.viewpoint_positions()
    assert all(np.linalg.norm(pos[i] - pos[j]) <= 3.0 + 1e-9 for i, j in sparse.edges)


def test_connectivity_records_follow_the_matterport_layout(houses: list[House]) -> None:
    house = houses[2]
    records = house_connectivity_records(house)
    n = len(house.viewpoints)
    assert len(records) == n
    edges = set(house.edges)
    for i, rec in enumerate(records):
        v = house.viewpoints[i]
        assert rec["image_id"] == v.viewpoint_id
        assert rec["included"] is True
        assert rec["height"] == pytest.approx(CAMERA_HEIGHT)
        assert (rec["pose"][3], rec["pose"][7], rec["pose"][11]) == (v.x, v.y, v.z)
        assert rec["pose"][12:] == [0.0, 0.0, 0.0, 1.0]
        assert len(rec["unobstructed"]) == len(rec["visible"]) == n
        for j in range(n):
            assert rec["unobstructed"][j] == ((min(i, j), max(i, j)) in edges)
            assert rec["visible"][j] or not rec["unobstructed"][j]  # visible is a superset
    visible = sum(sum(r["visible"]) for r in records)
    assert visible > 2 * len(edges)


@pytest.mark.parametrize("index", [0, 6])
def test_round_trip_through_scenes(houses: list[House], tmp_path: Path, index: int) -> None:
    house = houses[index]
    write_connectivity(tmp_path / "connectivity", house.scan, house_connectivity_records(house))
    graph = Scenes(tmp_path / "connectivity", cache_dir=tmp_path / "cache")[house.scan]
    assert graph.viewpoints == tuple(v.viewpoint_id for v in house.viewpoints)
    np.testing.assert_allclose(graph.positions, house.viewpoint_positions())
    assert graph.num_edges == len(house.edges)
    assert all(graph.has_edge(i, j) for i, j in house.edges)
    assert np.isfinite(graph.distances).all()
    path = graph.shortest_path(0, len(house.viewpoints) - 1)
    assert path[0] == 0 and path[-1] == len(house.viewpoints) - 1
