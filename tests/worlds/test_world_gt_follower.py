"""The R2R-CE ground truth of a world build (``{split}_gt.json.gz``) walks every reference path to its end."""

from __future__ import annotations

import math

import numpy as np

from vlnkit.scenes.procedural.generator import GeneratorConfig, generate_house
from vlnkit.scenes.procedural.navgraph import build_navgraph
from vlnkit.scenes.procedural.occupancy import OccupancyMap
from vlnkit.worlds.episodes import MAX_GT_STEPS, WAYPOINT_RADIUS, follow_waypoints


def test_waypoint_oracle_reaches_the_end_of_every_two_edge_path() -> None:
    # House seed 1 has two-edge paths whose straight line from the first waypoint to the
    # second clips a door frame: the old straight-line walk pushed into the wall up to
    # MAX_GT_STEPS there (half the episodes of a 10-house world).
    house = generate_house(1, GeneratorConfig(num_rooms=(3, 4), back_row_prob=0.0))
    house = house if house.viewpoints else build_navgraph(house)
    occ = OccupancyMap(house, 0)
    xy = [(v.x, v.y) for v in house.viewpoints]
    around: dict[int, list[int]] = {}
    for i, j in house.edges:
        around.setdefault(i, []).append(j)
        around.setdefault(j, []).append(i)
    walks = 0
    for j, near in around.items():
        for i in near:
            for k in (k for k in near if k != i):
                points, actions = follow_waypoints(occ, xy[i], 0.0, [xy[j], xy[k]])
                walks += 1
                assert len(actions) < MAX_GT_STEPS and actions[-1] == 0 and 0 not in actions[:-1]
                assert len(points) == len(actions)  # a position after every move, the start first
                assert math.dist(points[-1], xy[k]) <= WAYPOINT_RADIUS + 0.05, (i, j, k)
                moved = np.hypot(*np.diff(np.array(points), axis=0).T)  # (moves,)
                forward = np.array(actions[:-1]) == 1
                assert (moved[forward] > 0.05).all(), (i, j, k)  # never a forward step into a wall
                assert (moved[~forward] == 0).all()  # turns stay in place
    assert walks > 50
