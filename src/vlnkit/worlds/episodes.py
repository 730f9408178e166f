"""Episodes of a procedural world: R2R paths with generated instructions, REVERIE goals, R2R-CE."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vlnkit.datasets.episode import AUG_FIRST_PATH_ID, ContinuousInfo, Episode, path_episode
from vlnkit.datasets.procedural import InstructionGenerator
from vlnkit.envs.continuous import matterport_to_habitat
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.evaluation.metrics import SUCCESS_DISTANCE
from vlnkit.scenes.graph import NavGraph
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, House
from vlnkit.scenes.procedural.occupancy import TURN_ANGLE, OccupancyMap, follower_action

GOAL_RADIUS = SUCCESS_DISTANCE  # VLN-CE's goal radius is the success rule's 3 m
PATH_ID_BLOCK = 1000  # house i's paths are numbered from (i + 1) * block, a block per house
INSTRUCTION_SLOTS = 10  # a VLN-CE episode id is path_id * 10 + the instruction's index
WAYPOINT_RADIUS = 0.25  # the ground-truth follower moves on to the next waypoint this close
MAX_GT_STEPS = 500
_ACTION_IDS = {"forward": 1, "left": 2, "right": 3}  # Habitat ids of the follower's moves


def first_path_ids(houses: int, paths_per_house: int, instructions_per_path: int) -> list[int]:
    """Each house's first path id: ids unique across houses and splits, all below AUG_FIRST_PATH_ID.

    A house gets a block of 1000 ids (the next multiple of 1000 when it has more paths), so a
    world's ids are the same whatever its number of houses. Raises ConfigError, before any house
    is built, when the ids would reach the speaker's augmentation range or the VLN-CE episode ids
    (``path_id * 10 + instruction``) would collide.
    """
    if instructions_per_path > INSTRUCTION_SLOTS:
        raise ConfigError(f"WorldConfig.instructions_per_path: expected at most {INSTRUCTION_SLOTS} "
                          f"(VLN-CE episode ids are path_id * 10 + instruction), got {instructions_per_path}")
    block = PATH_ID_BLOCK * -(-paths_per_house // PATH_ID_BLOCK)  # ceil to a multiple of 1000
    last = houses * block + paths_per_house - 1
    if last >= AUG_FIRST_PATH_ID:
        most = (AUG_FIRST_PATH_ID - paths_per_house) // block
        raise ConfigError(
            f"WorldConfig.houses x paths_per_house: {houses} houses of {paths_per_house} paths would number "
            f"paths up to {last:,}, into the speaker's augmentation range (ids from {AUG_FIRST_PATH_ID:,}); "
            f"build at most {most} houses of {paths_per_house} paths")
    return [(i + 1) * block for i in range(houses)]


def r2r_episodes(
    house: House, graph: NavGraph, paths: Sequence[list[int]], first_path_id: int,
    rng: np.random.Generator, n: int, *, goals_per_start: int = 1,
) -> list[Episode]:
    """``n`` instructions per path (one Episode each), start headings drawn at random.

    With ``goals_per_start`` K > 1 the paths come in groups of K with one start; a group shares
    one heading, so its episodes begin at the same pose and differ in the instruction only.
    """
    gen = InstructionGenerator()
    out = []
    heading = 0.0
    for k, path in enumerate(paths):
        if k % goals_per_start == 0:
            heading = float(rng.random() * 2 * math.pi)
        texts = gen.describe(house, path, rng, style="r2r", n=n, start_heading=heading)
        out += [path_episode(graph, path, path_id=first_path_id + k, instruction=text, heading=heading,
                             instr_index=j) for j, text in enumerate(texts)]
    return out


def reverie_episodes(house: House, episodes: Sequence[Episode], rng: np.random.Generator,
                     paths: dict[int, list[int]], n: int) -> list[Episode]:
    """REVERIE-style goal instructions (one target object) for the paths whose goal room has objects."""
    gen = InstructionGenerator()
    out = []
    for ep in episodes:
        if ep.instr_index != 0 or ep.path_id is None:
            continue
        try:
            texts, targets = zip(*(gen.goal_instruction(house, paths[ep.path_id], rng) for _ in range(n)),
                                 strict=True)
        except DataFormatError:  # the goal room holds no object to refer to
            continue
        target = targets[0]
        texts = tuple(t for t, o in zip(texts, targets, strict=True) if o == target)
        for j, text in enumerate(texts):
            out.append(Episode(instr_id=f"{ep.path_id}_{target}_{j}", scan=ep.scan, instruction=text,
                               heading=ep.heading, path=ep.path, goal=ep.goal, path_id=ep.path_id,
                               instr_index=j, object_id=str(target), extra={"id": f"{ep.path_id}_{target}"}))
    return out


def _floor_point(house: House, i: int) -> tuple[float, float, float]:
    v = house.viewpoints[i]
    return (v.x, v.y, v.z - CAMERA_HEIGHT)


def _rotation(heading: float) -> tuple[float, float, float, float]:
    """Habitat (x, y, z, w) quaternion of a MatterSim heading (a rotation of -heading about +y)."""
    return (0.0, -math.sin(heading / 2), 0.0, math.cos(heading / 2))


def follow_waypoints(
    occ: OccupancyMap, start: tuple[float, float], heading: float, waypoints: Sequence[tuple[float, float]]
) -> tuple[list[tuple[float, float]], list[int]]:
    """The language-aligned oracle: walk the reference points in order with the geodesic follower.

    Each step asks :func:`~vlnkit.scenes.procedural.occupancy.follower_action` (forward 0.25 m,
    turn 15 deg, collision-aware, the env's own oracle) for the way to the next waypoint; move on
    when within WAYPOINT_RADIUS or when the follower stops there (reached or no step gains);
    STOP when it stops at the last. Returns the positions after each action (start first) and
    the Habitat action ids (0 STOP, 1 forward, 2 left, 3 right). (A straight-line walk toward
    each point used to push into a wall until MAX_GT_STEPS whenever the line clipped a door
    frame: about half the episodes of a world.)
    """
    x, y, h = start[0], start[1], heading
    points: list[tuple[float, float]] = [(x, y)]
    actions: list[int] = []
    target = 0
    while len(actions) < MAX_GT_STEPS - 1:
        while target < len(waypoints) - 1 and math.dist((x, y), waypoints[target]) <= WAYPOINT_RADIUS:
            target += 1
        move = follower_action(occ, x, y, h, waypoints[target]) if waypoints else "stop"
        if move == "stop":
            if target >= len(waypoints) - 1:
                break
            target += 1
            continue
        actions.append(_ACTION_IDS[move])
        if move == "forward":
            x, y, _ = occ.move(x, y, h, 0.25)
        else:
            h = (h + (TURN_ANGLE if move == "right" else -TURN_ANGLE)) % (2 * math.pi)
        points.append((x, y))
    actions.append(0)
    return points, actions


def continuous_episode(house: House, ep: Episode, path: list[int], occ: OccupancyMap,
                       tokens: tuple[int, ...]) -> Episode:
    """The VLN-CE version of an R2R episode, with the waypoint follower's ground truth."""
    pts = [_floor_point(house, i) for i in path]
    z = pts[0][2]
    walked, actions = follow_waypoints(occ, pts[0][:2], ep.heading, [p[:2] for p in pts[1:]])
    geodesic = occ.geodesic_distance(pts[0][:2], pts[-1][:2])
    info = ContinuousInfo(
        episode_id=int(ep.path_id or 0) * 10 + ep.instr_index, trajectory_id=int(ep.path_id or 0),
        scene_id=f"mp3d/{ep.scan}/{ep.scan}.glb",
        start_position=matterport_to_habitat(pts[0]), start_rotation=_rotation(ep.heading),
        goal_position=matterport_to_habitat(pts[-1]), goal_radius=GOAL_RADIUS,
        reference_path=tuple(matterport_to_habitat(p) for p in pts),
        geodesic_distance=round(geodesic, 4), instruction_tokens=tokens,
        gt_locations=tuple(matterport_to_habitat((wx, wy, z)) for wx, wy in walked),
        gt_actions=tuple(actions), gt_forward_steps=sum(a == 1 for a in actions),
    )
    return Episode(instr_id=str(info.episode_id), scan=ep.scan, instruction=ep.instruction,
                   heading=ep.heading, path=(), goal=None, path_id=info.trajectory_id,
                   instr_index=ep.instr_index, continuous=info)
