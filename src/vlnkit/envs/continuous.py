"""VLN-CE-style continuous navigation: forward 0.25 m, turn 15 deg, stop.

Agents are cylinders (radius 0.1 m, height 1.5 m, VLN-CE's) walking on one floor of a scan,
as a scene backend (:class:`vlnkit.scenes.backend.ContinuousBackend`) answers for it; the
default backend walks procedural occupancy maps
(:class:`vlnkit.scenes.procedural.occupancy.OccupancyMap`, built with that radius), where a
forward step walks in sub-steps of a quarter cell and stops before the first non-navigable one:
the agent ends at the wall, and the step counts as a collision. Actions are Habitat's ids:
STOP 0, MOVE_FORWARD 1, TURN_LEFT 2, TURN_RIGHT 3. Positions are Matterport coordinates (z up,
the agent's base on the floor); episodes in the VLN-CE format carry Habitat ones (y up) and are
converted on reset.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vlnkit.config import option
from vlnkit.datasets.episode import Episode
from vlnkit.envs.core import ArraySpec, EnvConfig, EnvState, NavEnvCore, Obs, ObservationBuilder, ObsSpec
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.backend import ContinuousBackend, Floor, FollowerBackend, OccupancyBackend, floor_at
from vlnkit.scenes.procedural.coords import habitat_to_matterport
from vlnkit.scenes.procedural.coords import matterport_to_habitat as matterport_to_habitat  # re-exported
from vlnkit.scenes.procedural.coords import storey_of as storey_of  # re-exported
from vlnkit.scenes.procedural.occupancy import FORWARD_STEP, TURN_ANGLE, OccupancyMap

BASE_KEYS = ("scan", "position", "heading", "step", "done", "collisions", "instructions", "instr_ids")
_RESET_KEYS = frozenset({"episodes", "mask", "positions", "headings", "scans"})


def vlnce_heading(heading: float) -> float:
    """VLN-CE's heading (its HeadingSensor: radians counter-clockwise about +y) of a MatterSim heading."""
    return math.atan2(-math.sin(heading), math.cos(heading))


def vlnce_entries(trajectory: Sequence[Sequence[float]], stopped: bool) -> list[dict[str, Any]]:
    """One agent's (x, y, z, heading) rows as VLN-CE inference entries ``{position, heading, stop}``.

    Positions in Habitat coordinates, one entry per pose (start first), as VLN-CE's inference
    writes them; ``stop`` is true on the last entry of an agent that called STOP.
    """
    last = len(trajectory) - 1
    return [{"position": list(matterport_to_habitat(row[:3])), "heading": vlnce_heading(row[3]),
             "stop": stopped and k == last} for k, row in enumerate(trajectory)]


def episode_floors(episodes: Sequence[Episode]) -> list[Floor]:
    """The (scan, storey) each continuous episode starts on (floors every STOREY_HEIGHT metres)."""
    out = []
    for ep in episodes:
        if ep.continuous is None:
            raise DataFormatError("not a continuous (VLN-CE) episode", record=ep.instr_id, field="continuous")
        out.append((ep.scan, storey_of(habitat_to_matterport(ep.continuous.start_position)[2])))
    return out


@dataclass(frozen=True)
class ContinuousConfig(EnvConfig):
    """Settings of a continuous env (EnvConfig's, with VLN-CE's step limit and action sizes)."""

    batch_size: int = option(8, help="B, agents stepped together.")
    max_steps: int = option(500, help="An agent is truncated after this many actions (VLN-CE: 500).")
    forward_step: float = option(FORWARD_STEP, help="Metres per MOVE_FORWARD.")
    turn_angle: float = option(TURN_ANGLE, help="Radians per TURN_LEFT / TURN_RIGHT.")

    def validate(self) -> None:
        super().validate()
        self.check_above_zero("forward_step", "turn_angle")


class ContinuousEnv(NavEnvCore):
    """B agents walking in continuous space on the floors of a scene backend (one per scan and storey).

    ``world`` is a :class:`ContinuousBackend`, or a mapping ``(scan, storey) -> OccupancyMap``
    for the default :class:`OccupancyBackend`. ``reset(options=...)``: ``episodes`` (VLN-CE
    episodes with ``Episode.continuous``), or random starts ``positions`` ((n, 3) Matterport
    floor points), ``headings`` ((n,) radians) and ``scans`` (n scan ids); ``mask`` ((B,) bool)
    restarts only those agents. ``step`` returns ``reward`` = geodesic metres gained toward the
    goal (0 when unknown), ``terminated`` on STOP, ``truncated`` after ``max_steps``.
    ``info["distance"]`` holds the geodesic distance to the goal (nan when unknown):
    observations never contain it. Reset, masks, seeding and episode order are NavEnvCore's.
    """

    STOP: ClassVar[int] = 0
    FORWARD: ClassVar[int] = 1
    LEFT: ClassVar[int] = 2
    RIGHT: ClassVar[int] = 3
    base_keys: ClassVar[tuple[str, ...]] = BASE_KEYS
    pose_keys: ClassVar[tuple[str, ...]] = ("position", "heading", "step")
    reset_keys: ClassVar[frozenset[str]] = _RESET_KEYS
    config: ContinuousConfig

    def __init__(
        self,
        world: Mapping[Floor, OccupancyMap] | ContinuousBackend,
        episodes: Sequence[Episode] = (),
        batch_size: int = 8,
        *,
        max_steps: int = 500,
        seed: int | None = None,
        shuffle: bool = False,
        builders: Sequence[ObservationBuilder] = (),
    ) -> None:
        self.config = ContinuousConfig(batch_size=batch_size, max_steps=max_steps, seed=seed, shuffle=shuffle)
        self.backend: ContinuousBackend = OccupancyBackend(world) if isinstance(world, Mapping) else world
        self.keys: list[Floor] = list(self.backend.floors())
        self._key_index = {key: m for m, key in enumerate(self.keys)}
        self.episodes = list(episodes)
        self.builders = list(builders)
        self._allocate()
        self._init_core()

    def _allocate(self) -> None:
        b, t = self.config.batch_size, self.config.max_steps
        self._map = np.zeros(b, dtype=np.int64)  # (B,) index into self.keys
        self._xy = np.zeros((b, 2))  # (B, 2) Matterport x, y of the agent's base
        self._z = np.zeros(b)  # (B,) floor height
        self._heading = np.zeros(b)  # (B,) radians, clockwise from +y
        self._t = np.zeros(b, dtype=np.int64)  # (B,) actions taken
        self._collisions = np.zeros(b, dtype=np.int64)  # (B,) forward steps stopped by geometry
        self._term = np.zeros(b, dtype=bool)
        self._trunc = np.zeros(b, dtype=bool)
        self._active = np.ones(b, dtype=bool)  # (B,) neither stopped nor truncated
        self._goal = np.full((b, 2), np.nan)  # (B, 2) goal x, y (nan: unknown)
        self._dist = np.zeros(b)  # (B,) geodesic distance to goal (0 when unknown)
        self._traj = np.zeros((b, t + 1, 4))  # (B, T+1, 4) x, y, z, heading after each action
        self._traj_len = np.zeros(b, dtype=np.int64)
        self._instr = [""] * b
        self._ids = [""] * b

    # ------------------------------------------------------------------ NavEnvCore hooks

    def _reset(self, idx: np.ndarray, options: dict[str, Any]) -> None:
        """Restart agents ``idx`` at random starts or at episodes (given, else the env's next)."""
        self._check_option_lengths(options, len(idx))
        if options.get("positions") is not None:
            self._start_random(idx, options)
            return
        eps = options.get("episodes")
        if eps is None:
            eps = [self.episodes[i] for i in self._next_rows(len(idx)).tolist()]
        elif len(eps) == self.batch_size != len(idx):
            eps = [eps[i] for i in idx.tolist()]
        if len(eps) != len(idx):
            raise ConfigError(f"reset option 'episodes': expected {len(idx)} episodes, got {len(eps)}")
        self._start_episodes(idx, list(eps))

    def _step(self, a: np.ndarray) -> np.ndarray:
        """Turn, walk, stop; the (B,) geodesic metres gained."""
        moving = self._active & (a != self.STOP)  # (B,)
        self._term |= self._active & (a == self.STOP)
        turn = np.where(a == self.LEFT, -1.0, np.where(a == self.RIGHT, 1.0, 0.0))  # (B,)
        self._heading = np.where(moving, (self._heading + turn * self.config.turn_angle) % (2 * math.pi),
                                 self._heading)
        walked = np.flatnonzero(moving & (a == self.FORWARD))  # (W,) only these change position
        self._forward(walked)
        self._t += moving
        self._trunc |= moving & (self._t >= self.config.max_steps)
        self._active = ~(self._term | self._trunc)
        dist = self._dist.copy()  # (B,)
        dist[walked] = self._distances(walked)
        reward = np.where(moving, self._dist - dist, 0.0)  # (B,)
        self._dist = dist
        self._record(moving)
        return reward

    def _build_obs(self) -> tuple[Obs, EnvState | None]:
        pos = np.concatenate([self._xy, self._z[:, None]], axis=1)  # (B, 3)
        obs: Obs = {
            "scan": self._map.copy(),  # (B,) int64 index into env.keys (scan, storey)
            "position": pos,  # (B, 3) float64 Matterport x, y, z of the agent's base
            "heading": self._heading.copy(),  # (B,) float64 radians clockwise from +y
            "step": self._t.copy(),  # (B,) int64 actions taken
            "done": ~self._active,  # (B,) bool
            "collisions": self._collisions.copy(),  # (B,) int64 collisions so far
            "instructions": list(self._instr),  # list of B str
            "instr_ids": list(self._ids),  # list of B str
        }
        if not self.builders:
            return obs, None
        state = EnvState(scans=[scan for scan, _ in self.keys], scan=obs["scan"], position=pos,
                         heading=obs["heading"], elevation=np.zeros(self.batch_size))
        return obs, state

    def _base_spec(self) -> ObsSpec:
        return {"scan": ArraySpec("int64"), "position": ArraySpec("float64", (3,)),
                "heading": ArraySpec("float64"), "step": ArraySpec("int64"), "done": ArraySpec("bool"),
                "collisions": ArraySpec("int64"), "instructions": ArraySpec("str"),
                "instr_ids": ArraySpec("str")}

    def trajectories(self) -> list[dict[str, Any]]:
        """Per agent: ``instr_id`` and the (x, y, z, heading) after each action, start first."""
        return [{"instr_id": self._ids[b], "trajectory": self._traj[b, : self._traj_len[b]].tolist()}
                for b in range(self.batch_size)]

    def random_actions(self, rng: np.random.Generator) -> np.ndarray:
        """Uniformly random actions (STOP included)."""
        return self.actions_from_uniform(rng.random((self.batch_size, 3)))

    def actions_from_uniform(self, u: np.ndarray) -> np.ndarray:
        """(B, 3) uniforms -> actions; agent b's depends on u[b] only."""
        return (np.asarray(u)[:, 0] * 4).astype(np.int64)

    def random_start_options(self, rng: np.random.Generator) -> dict[str, Any]:
        """Reset options placing every agent at a random navigable point of a random floor."""
        keys = [self.keys[i] for i in rng.integers(0, len(self.keys), self.batch_size)]
        points = [self.backend.random_point(k, rng) for k in keys]
        positions = np.array([(x, y, self.backend.floor_height(k))
                              for (x, y), k in zip(points, keys, strict=True)])  # (B, 3)
        return {"positions": positions, "headings": rng.random(self.batch_size) * 2 * math.pi,
                "scans": [k[0] for k in keys]}

    def oracle_actions(self) -> np.ndarray:
        """(B,) the geodesic shortest-path follower's action for each running agent (STOP if done)."""
        out = np.zeros(self.batch_size, dtype=np.int64)
        running = self._active  # (B,)
        lost = running & np.isnan(self._goal[:, 0])  # (B,)
        if lost.any():
            raise ConfigError(f"continuous oracle: agent {int(np.argmax(lost))} has no known goal")
        if not isinstance(self.backend, FollowerBackend):
            raise ConfigError(f"continuous oracle: the backend {type(self.backend).__name__} has no "
                              "follower_actions")
        for m, rows in self._by_floor(np.flatnonzero(running)):
            out[rows] = self.backend.follower_actions(self.keys[m], self._xy[rows], self._heading[rows],
                                                      self._goal[rows])
        return out

    # ------------------------------------------------------------------ internals

    def _info(self) -> dict[str, Any]:
        known = ~np.isnan(self._goal[:, 0])
        return {"distance": np.where(known, self._dist, np.nan)}

    def _map_index(self, scan: str, z: float, where: str) -> int:
        return self._key_index[floor_at(self.backend, scan, z, where)]

    def _by_floor(self, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """``rows`` grouped by the floor their agents stand on: (floor index, rows) pairs."""
        if len(rows) == 0:
            return []
        maps = self._map[rows]  # (R,)
        if maps.min() == maps.max():  # the common case: one floor
            return [(int(maps[0]), rows)]
        return [(m, rows[maps == m]) for m in np.unique(maps).tolist()]

    def _start_episodes(self, idx: np.ndarray, eps: Sequence[Episode]) -> None:
        """Place agents ``idx`` at their episodes' starts (all checked before any is placed)."""
        floors, starts, goals = [], [], []
        for ep in eps:
            info = ep.continuous
            if info is None:
                raise DataFormatError("not a continuous (VLN-CE) episode", record=ep.instr_id,
                                      field="continuous")
            start = habitat_to_matterport(info.start_position)
            floors.append(self._map_index(ep.scan, start[2], ep.instr_id))
            starts.append(start)
            goals.append(habitat_to_matterport(info.goal_position)[:2])
        heads = np.array([ep.heading for ep in eps], dtype=np.float64)  # (n,)
        self._place(idx, np.array(floors, dtype=np.int64), np.array(starts).reshape(-1, 3), heads,
                    np.array(goals).reshape(-1, 2))
        for row, ep in zip(idx.tolist(), eps, strict=True):
            self._instr[row], self._ids[row] = ep.instruction, ep.instr_id

    def _start_random(self, idx: np.ndarray, options: dict[str, Any]) -> None:
        n = len(idx)
        pos = np.asarray(self._per_agent(options, "positions", idx), dtype=np.float64)
        pos = pos.reshape(-1, 3)  # (n, 3)
        given = options.get("headings")
        heads = np.zeros(n) if given is None else self._per_agent(options, "headings", idx)
        heads = np.asarray(heads, dtype=np.float64).reshape(-1)  # (n,)
        given = options.get("scans")
        scans = [] if given is None else [str(s) for s in self._per_agent(options, "scans", idx)]
        if len(pos) != n or len(heads) != n or len(scans) != n:
            raise ConfigError(f"reset options 'positions', 'headings', 'scans': expected {n} of each")
        floors = np.array([self._map_index(scans[k], pos[k, 2], f"random start {k}") for k in range(n)],
                          dtype=np.int64)
        self._place(idx, floors, pos, heads, np.full((n, 2), np.nan))
        for row in idx.tolist():
            self._instr[row], self._ids[row] = "", ""

    def _place(self, rows: np.ndarray, floors: np.ndarray, pos: np.ndarray, heading: np.ndarray,
               goal: np.ndarray) -> None:
        """Start agents ``rows`` (R,): ``floors`` (R,), ``pos`` (R, 3), ``heading`` (R,), ``goal`` (R, 2)."""
        self._map[rows], self._xy[rows], self._z[rows] = floors, pos[:, :2], pos[:, 2]
        self._heading[rows] = heading % (2 * math.pi)
        self._t[rows] = self._collisions[rows] = 0
        self._term[rows] = self._trunc[rows] = False
        self._active[rows] = True
        self._goal[rows] = goal
        self._dist[rows] = self._distances(rows)
        self._traj[rows, 0] = np.column_stack([self._xy[rows], self._z[rows], self._heading[rows]])
        self._traj_len[rows] = 1

    def _check_actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.batch_size,) or a.dtype.kind not in "iu":
            raise ConfigError(f"ContinuousEnv actions: expected ({self.batch_size},) integers "
                              f"(0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT), got {a.dtype} {a.shape}")
        bad = ((a < 0) | (a > 3)) & self._active
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigError(f"ContinuousEnv actions: agent {i} chose {int(a[i])}; expected 0..3")
        return a.astype(np.int64)

    def _forward(self, rows: np.ndarray) -> None:
        """Walk agents ``rows`` forward, each stopping before its first blocked sub-step."""
        for m, sel in self._by_floor(rows):  # one vectorized walk per floor
            self._xy[sel], hit = self.backend.move(self.keys[m], self._xy[sel], self._heading[sel],
                                                   self.config.forward_step)
            self._collisions[sel] += hit

    def _distances(self, rows: np.ndarray) -> np.ndarray:
        """(R,) geodesic distance to the goal of agents ``rows`` (0 for those without one)."""
        out = np.zeros(len(rows))
        known = np.flatnonzero(~np.isnan(self._goal[rows, 0]))  # (K,) positions in rows
        for m, agents in self._by_floor(rows[known]):  # one gather per floor
            sel = known if len(agents) == len(known) else known[self._map[rows[known]] == m]
            out[sel] = self.backend.geodesic_distance(self.keys[m], self._xy[agents], self._goal[agents])
        return out

    def _record(self, moved: np.ndarray) -> None:
        rows = np.flatnonzero(moved)
        k = self._traj_len[rows]
        self._traj[rows, k, :2] = self._xy[rows]
        self._traj[rows, k, 2] = self._z[rows]
        self._traj[rows, k, 3] = self._heading[rows]
        self._traj_len[rows] += 1
