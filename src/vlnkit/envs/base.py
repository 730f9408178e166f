"""The batched discrete navigation env over compiled Matterport nav-graphs.

The public contract (``reset``/``step``, masks, seeding, the observation cache) is
:class:`~vlnkit.envs.core.NavEnvCore`'s; this class adds the nav-graph world and subclasses
supply the action space (``_check_actions``, ``_move``, ``_build_obs``). All per-agent state
lives in preallocated (B,) arrays, the camera pose of agent b as one integer
``pose = (viewpoint * 12 + heading_index) * 3 + elevation_index``; no step, reset or
observation loops over the batch in Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from vlnkit.datasets.episode import Episode
from vlnkit.envs.core import (
    ArraySpec,
    EnvConfig,
    EnvState,
    GraphState,
    Info,
    NavEnvCore,
    Obs,
    ObservationBuilder,
    ObsSpec,
    TargetLayout,
)
from vlnkit.envs.episodes import ResolvedEpisodes, resolve_episodes
from vlnkit.envs.geometry import (
    ELEVATIONS,
    HEADINGS,
    NUM_ELEVATIONS,
    NUM_HEADINGS,
    snap_heading,
    view_angle_table,
)
from vlnkit.envs.tables import CompiledTables, compile_tables
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes

VIEW_ANGLES = view_angle_table()  # (12, 36, 2) view heading relative to the agent, view elevation
_VIEW_ANGLE_ROWS = VIEW_ANGLES.reshape(NUM_HEADINGS, -1)  # (12, 72): .take(axis=0) is the fast gather
_LEVEL = 1  # elevation index of a level camera
NUM_POSES = NUM_HEADINGS * NUM_ELEVATIONS  # camera poses per viewpoint; pose = (vp * 12 + h) * 3 + e
BASE_KEYS = ("scan", "viewpoint", "heading", "elevation", "view_index", "step", "done",
             "view_angles", "instructions", "instr_ids")  # in every env's observation
_RESET_KEYS = frozenset({"episodes", "mask", "starts", "headings", "heading_indices"})


def view_angles(heading_index: np.ndarray) -> np.ndarray:
    """(B, 36, 2): per agent, each view's heading relative to the agent's, and its elevation."""
    return _VIEW_ANGLE_ROWS.take(heading_index, axis=0).reshape(-1, 36, 2)


def _as_index_array(value: Any, n: int, name: str, high: int) -> np.ndarray:
    """An (n,) int64 array with values in [0, high), or a ConfigError naming ``name``."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iu" or arr.shape != (n,):
        raise ConfigError(f"reset option {name!r}: expected {n} integers, got {arr.dtype} {arr.shape}")
    arr = arr.astype(np.int64, copy=False)
    if np.count_nonzero(arr.view(np.uint64) >= high):  # negatives wrap high
        raise ConfigError(f"reset option {name!r}: values must lie in [0, {high})")
    return arr


class BatchedNavEnv(NavEnvCore):
    """B agents navigating compiled Matterport scans; subclasses define the action space.

    ``reset(options=...)`` keys: ``episodes`` (list of :class:`Episode`, one per reset agent);
    ``mask`` ((B,) bool: reset only those agents, the rest keep going); ``starts`` (global
    viewpoint indices, one per reset agent or (B,), for random starts with unknown goal and
    empty instruction; see ``tables.start_viewpoints()`` / ``sample_starts``) with
    ``heading_indices`` (ints, taken mod 12) or ``headings`` (radians, snapped), default 0.
    With neither ``episodes`` nor ``starts`` the next episodes of the env's list are used
    (in order, or shuffled per epoch with ``shuffle=True``; ``reset(seed=...)`` restarts them).

    ``step`` returns per agent: ``reward`` (B,) float64, the metres by which the shortest-path
    distance to the goal shrank (0 where the goal is unknown or the agent has finished);
    ``terminated`` (B,) bool, the agent has chosen STOP; ``truncated`` (B,) bool, it has taken
    ``max_steps`` actions without stopping. Both flags stay set until the agent is reset, and a
    finished agent ignores its actions. ``info["distance"]`` is the (B,) distance to the goal
    (nan where unknown); observations never contain it.
    """

    STOP: ClassVar[Any]
    target_prefix: ClassVar[str]
    default_max_steps: ClassVar[int] = 30
    base_keys: ClassVar[tuple[str, ...]] = BASE_KEYS  # in every observation
    pose_keys: ClassVar[tuple[str, ...]] = ("viewpoint", "heading", "elevation", "view_index", "step")
    reset_keys: ClassVar[frozenset[str]] = _RESET_KEYS

    def __init__(
        self,
        scenes: Scenes,
        episodes: Sequence[Episode] = (),
        batch_size: int = 64,
        *,
        max_steps: int | None = None,
        seed: int | None = None,
        shuffle: bool = False,
        scans: Sequence[str] = (),
        tables: CompiledTables | None = None,
        builders: Sequence[ObservationBuilder] = (),
    ) -> None:
        steps = self.default_max_steps if max_steps is None else max_steps
        self.config = EnvConfig(batch_size=batch_size, max_steps=steps, seed=seed, shuffle=shuffle)
        wanted = list(dict.fromkeys([*scans, *(ep.scan for ep in episodes)]))
        if tables is None and not wanted:
            raise ConfigError(f"{type(self).__name__}: give episodes or scans=[...] (which scans to load)")
        self.tables = tables if tables is not None else compile_tables(scenes, wanted)
        self.scenes = scenes
        self.episodes = list(episodes)
        self.builders = list(builders)
        self._resolved = resolve_episodes(self.tables, self.episodes)
        self._allocate()
        self._init_core()

    def _allocate(self) -> None:
        """Preallocate the per-agent state arrays."""
        b = self.config.batch_size
        self._pose = np.full(b, _LEVEL, dtype=np.int64)  # (B,) (viewpoint * 12 + heading) * 3 + elevation
        self._active = np.zeros(b, dtype=bool)  # (B,) neither stopped nor truncated
        self._t = np.zeros(b, dtype=np.int64)  # (B,) actions taken in this episode
        self._term = np.zeros(b, dtype=bool)  # (B,) chose STOP
        self._trunc = np.zeros(b, dtype=bool)  # (B,) ran out of steps
        self._goal = np.full(b, -1, dtype=np.int64)  # (B,) global goal, -1 unknown
        self._goal_col = np.zeros(b, dtype=np.int64)  # (B,) goal's column in the distance rows
        self._dist = np.zeros(b)  # (B,) current distance to goal (0 when unknown)
        self._nan = np.zeros(b)  # (B,) 0 where the goal is known, nan where not
        self._traj = np.zeros((b, self.config.max_steps + 2), dtype=np.int64)  # (B, T+2) poses
        self._traj_flat = self._traj.reshape(-1)  # (B * (T+2),) the same memory
        self._traj_row = np.arange(b) * (self.config.max_steps + 2)  # (B,) start of each row
        self._traj_len = np.zeros(b, dtype=np.int64)  # (B,) entries recorded
        self._instr = np.full(b, "", dtype=object)  # (B,) str
        self._ids = np.full(b, "", dtype=object)  # (B,) str
        self._has_text = np.zeros(b, dtype=bool)  # (B,) started from an episode (not a random start)
        self._n_text = 0  # number of such agents
        self._pose_row_base = np.repeat(self.tables.row_base, NUM_POSES)  # (V*36,) distance row per pose

    # ----------------------------------------------------------------- public extras

    def trajectories(self) -> list[dict[str, Any]]:
        """The current batch in the official submission format, start entry first."""
        out = []
        for b in range(self.batch_size):
            poses = self._traj[b, : self._traj_len[b]]  # (n,)
            vps, rest = np.divmod(poses, NUM_POSES)
            heads = HEADINGS[rest // NUM_ELEVATIONS].tolist()
            elevs = ELEVATIONS[rest % NUM_ELEVATIONS].tolist()
            ids = [self.tables.viewpoint_ids[v] for v in vps.tolist()]
            out.append({"instr_id": self._ids[b],
                        "trajectory": [list(e) for e in zip(ids, heads, elevs, strict=True)]})
        return out

    def sample_starts(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n random (global start viewpoint, heading index) pairs from ``np_random``."""
        pool = self.tables.start_viewpoints()
        return pool[self.np_random.integers(0, len(pool), n)], self.np_random.integers(0, NUM_HEADINGS, n)

    def random_start_options(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Reset options starting every agent at a random viewpoint and heading (drawn from ``rng``)."""
        pool = self.tables.start_viewpoints()
        if len(pool) == 0:
            raise ConfigError("the env's scans have no start viewpoint")
        return {"starts": pool[rng.integers(0, len(pool), self.batch_size)],
                "heading_indices": rng.integers(0, NUM_HEADINGS, self.batch_size)}

    @property
    def unwrapped(self) -> BatchedNavEnv:
        """This env (wrappers return the env they wrap)."""
        return self

    @property
    def target_layout(self) -> TargetLayout:
        """The action targets of this action space."""
        return TargetLayout(self.target_prefix, self._target_width())

    @property
    def viewpoint(self) -> np.ndarray:
        """(B,) global viewpoint index of each agent."""
        return self._pose // NUM_POSES

    @property
    def heading_index(self) -> np.ndarray:
        """(B,) heading index 0..11."""
        return self._pose // NUM_ELEVATIONS % NUM_HEADINGS

    @property
    def elevation_index(self) -> np.ndarray:
        """(B,) elevation index 0..2."""
        return self._pose % NUM_ELEVATIONS

    @property
    def goal(self) -> np.ndarray:
        """(B,) global goal viewpoint, -1 where unknown."""
        return self._goal.copy()

    def set_goal(self, b: int, goal: int) -> None:
        """Move agent ``b``'s goal to the global viewpoint ``goal`` mid-episode (distance updated).

        For wrappers that decide the goal as the episode unfolds (a backdoor's trigger place).
        """
        t = self.tables
        here = int(self.viewpoint[b])
        if not 0 <= goal < len(t.vp_local) or t.vp_scan[goal] != t.vp_scan[here]:
            scan = t.scans[t.vp_scan[here]]
            raise ConfigError(f"set_goal: viewpoint {goal} is not on agent {b}'s scan {scan}")
        col = int(t.vp_local[goal])
        self._goal[b], self._goal_col[b], self._nan[b] = goal, col, 0.0
        self._dist[b] = t.dist_flat[t.row_base[here] + col]

    # ----------------------------------------------------------------- reset

    def _reset(self, idx: np.ndarray, options: dict[str, Any]) -> None:
        if options.get("starts") is not None and options.get("episodes") is not None:
            raise ConfigError("reset options 'starts' and 'episodes' exclude each other")
        if options.get("starts") is not None:
            self._start_random(idx, options)
        elif options.get("episodes") is not None:
            eps = list(options["episodes"])
            if len(eps) != len(idx):
                raise ConfigError(f"reset option 'episodes': expected {len(idx)} episodes, got {len(eps)}")
            self._start(idx, resolve_episodes(self.tables, eps))
        else:
            self._start(idx, self._resolved.take(self._next_rows(len(idx))))

    def _start_random(self, idx: np.ndarray, options: dict[str, Any]) -> None:
        """Random-start episodes: given start viewpoints and headings, goal unknown."""
        n, t = len(idx), self.tables
        starts = _as_index_array(self._per_agent(options, "starts", idx), n, "starts", t.num_viewpoints)
        heads = self._start_headings(options, idx)
        if n == 1:  # one agent: scalar writes cost a fraction of fancy-indexed ones
            self._start_one(int(idx[0]), int(starts[0]), int(heads[0]), -1, None)
            return
        self._goal[idx] = -1
        self._goal_col[idx] = t.unknown_goal_col[starts]
        self._dist[idx] = 0.0
        self._nan[idx] = math.nan
        if self._n_text:  # skipped when no agent holds an instruction (random-start workloads)
            self._instr[idx] = ""
            self._ids[idx] = ""
            self._has_text[idx] = False
            self._n_text = int(np.count_nonzero(self._has_text))
        self._begin(idx, (starts * NUM_HEADINGS + heads) * NUM_ELEVATIONS + _LEVEL)

    def _start_headings(self, options: dict[str, Any], idx: np.ndarray) -> np.ndarray:
        """(n,) heading indices from ``heading_indices`` (mod 12) or ``headings`` (snapped), else 0."""
        n = len(idx)
        for key in ("heading_indices", "headings"):
            if options.get(key) is None:
                continue
            value = self._per_agent(options, key, idx)
            kinds = "iu" if key == "heading_indices" else "iuf"
            if value.dtype.kind not in kinds or value.shape != (n,):
                raise ConfigError(
                    f"reset option {key!r}: expected {n} numbers, got {value.dtype} {value.shape}"
                )
            return value % NUM_HEADINGS if key == "heading_indices" else snap_heading(value)
        return np.zeros(n, dtype=np.int64)

    def _start(self, idx: np.ndarray, eps: ResolvedEpisodes) -> None:
        """Start resolved episodes for the agents ``idx`` (level camera, snapped heading)."""
        t = self.tables
        if len(idx) == 1:
            text = (str(eps.instruction[0]), str(eps.instr_id[0]))
            self._start_one(int(idx[0]), int(eps.start[0]), int(eps.heading_index[0]), int(eps.goal[0]), text)
            return
        known = eps.goal >= 0  # (n,)
        col = np.where(known, t.vp_local[np.maximum(eps.goal, 0)], t.unknown_goal_col[eps.start])
        self._goal[idx] = eps.goal
        self._goal_col[idx] = col
        self._dist[idx] = t.dist_flat[t.row_base[eps.start] + col]
        self._nan[idx] = np.where(known, 0.0, math.nan)
        self._instr[idx] = eps.instruction
        self._ids[idx] = eps.instr_id
        self._has_text[idx] = True
        self._n_text = int(np.count_nonzero(self._has_text))
        self._begin(idx, (eps.start * NUM_HEADINGS + eps.heading_index) * NUM_ELEVATIONS + _LEVEL)

    def _start_one(self, b: int, start: int, heading_index: int, goal: int,
                   text: tuple[str, str] | None) -> None:
        """``_start`` / ``_start_random`` for the one agent ``b`` on Python scalars: the same state.

        ``text`` is the episode's (instruction, instr_id), None for a random start.
        """
        t = self.tables
        col = int(t.vp_local[goal]) if goal >= 0 else int(t.unknown_goal_col[start])
        self._goal[b], self._goal_col[b] = goal, col
        self._dist[b] = t.dist_flat[t.row_base[start] + col]
        self._nan[b] = 0.0 if goal >= 0 else math.nan
        if text is not None or self._n_text:  # agents without text hold "" already
            self._instr[b], self._ids[b] = text if text is not None else ("", "")
            self._n_text += int(text is not None) - int(self._has_text[b])
            self._has_text[b] = text is not None
        pose = (start * NUM_HEADINGS + heading_index) * NUM_ELEVATIONS + _LEVEL
        self._pose[b], self._active[b], self._t[b] = pose, True, 0
        self._term[b] = self._trunc[b] = False
        self._traj[b, 0], self._traj_len[b] = pose, 1
        self._on_begin(np.array([b]))

    def _begin(self, idx: np.ndarray, pose: np.ndarray) -> None:
        """Place agents ``idx`` at their start poses and reset their counters and trajectory."""
        self._pose[idx] = pose
        self._active[idx] = True
        self._t[idx] = 0
        self._term[idx] = False
        self._trunc[idx] = False
        self._traj[idx, 0] = pose
        self._traj_len[idx] = 1
        self._on_begin(idx)

    def _on_begin(self, idx: np.ndarray) -> None:
        """Subclass hook after agents ``idx`` were (re)started."""

    # ----------------------------------------------------------------- step

    def _move(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Update ``_pose`` of the active agents; return (B,) bool: those that did not STOP."""
        raise NotImplementedError

    def _move_one(self, actions: np.ndarray, pose: int) -> int:
        """Batch-of-one ``_move``: agent 0's new pose from pose ``pose``, or -1 for STOP."""
        raise NotImplementedError

    def _step(self, actions: np.ndarray) -> np.ndarray:
        if self.batch_size == 1:
            return self._step_one(actions)
        active = self._active  # (B,)
        moved = self._move(actions, active)  # (B,)
        self._t += active
        self._term |= active ^ moved  # active agents that did not move chose STOP
        late = moved & (self._t >= self.config.max_steps)  # (B,)
        self._trunc |= late
        self._active = moved ^ late
        dist = self.tables.dist_flat[self._pose_row_base[self._pose] + self._goal_col]  # (B,)
        reward = self._dist - dist  # (B,) metres gained this step (0 where the goal is unknown)
        self._dist = dist
        self._traj_flat[self._traj_row + self._traj_len] = self._pose
        self._traj_len += moved
        return reward

    def _step_one(self, actions: np.ndarray) -> np.ndarray:
        """``_step`` for a batch of one, on Python scalars: the same rules as the batched path.

        At B = 1 the batched path's cost is all per-call overhead (a numpy call costs about as
        much for one agent as for a hundred), so one agent is stepped with scalar reads and
        writes instead; the conformance suite and a lockstep test hold both paths to the same
        results.
        """
        if not self._active[0]:
            return np.zeros(1)
        new = self._move_one(actions, int(self._pose[0]))
        t = int(self._t[0]) + 1
        self._t[0] = t
        if new < 0:  # STOP: the agent stays and finishes
            self._term[0], self._active[0] = True, False
            return np.zeros(1)
        if t >= self.config.max_steps:
            self._trunc[0], self._active[0] = True, False
        self._pose[0] = new
        n = int(self._traj_len[0])
        self._traj[0, n] = new
        self._traj_len[0] = n + 1
        dist = self.tables.dist_flat[self._pose_row_base[new] + int(self._goal_col[0])]
        reward = self._dist - dist  # (1,) metres gained this step
        self._dist[0] = dist
        return reward

    # ----------------------------------------------------------------- observations

    def _target_width(self) -> int:
        """T, the padded number of action targets (K candidates or L navigable locations)."""
        raise NotImplementedError

    def _base_spec(self) -> ObsSpec:
        i8, f8, tw = "int64", "float64", (self._target_width(),)
        spec = {"scan": ArraySpec(i8), "viewpoint": ArraySpec(i8), "heading": ArraySpec(f8),
                "elevation": ArraySpec(f8), "view_index": ArraySpec(i8), "step": ArraySpec(i8),
                "done": ArraySpec("bool"), "view_angles": ArraySpec(f8, (36, 2)),
                "instructions": ArraySpec("str"), "instr_ids": ArraySpec("str")}
        p = self.target_prefix
        spec.update({f"{p}_viewpoint": ArraySpec(i8, tw), f"{p}_rel_heading": ArraySpec(f8, tw),
                     f"{p}_rel_elevation": ArraySpec(f8, tw), f"{p}_distance": ArraySpec(f8, tw),
                     f"{p}_mask": ArraySpec("bool", tw), f"{p}_count": ArraySpec(i8)})
        return spec

    def _graph_state(self, vp: np.ndarray, h: np.ndarray, e: np.ndarray, obs: Obs,
                     target_view: np.ndarray) -> EnvState:
        """The builders' view of agents at poses (vp, h, e) with the targets in ``obs``."""
        p = self.target_prefix
        graph = GraphState(self.tables, vp, h, e, p, obs[f"{p}_viewpoint"], target_view,
                           obs[f"{p}_rel_heading"], obs[f"{p}_rel_elevation"], obs[f"{p}_mask"])
        return EnvState(self.tables.scans, obs["scan"], self.tables.positions[vp], obs["heading"],
                        obs["elevation"], graph)

    def _set_table(self, table: np.ndarray, poses_per_row: int) -> None:
        """Keep the structured observation table (one row per ``poses_per_row`` consecutive poses).

        Rows are gathered as raw bytes and viewed as records again: numpy gathers and copies
        structured records field by field, several times slower than plain bytes.
        """
        self._table = table  # (R,) structured
        self._table_bytes = table.view(np.uint8).reshape(len(table), table.dtype.itemsize)  # (R, itemsize)
        self._poses_per_row = poses_per_row

    def _agent_rows(self) -> np.ndarray:
        """(B,) the agents' table rows: fresh records, whose field views are the observation arrays."""
        if self.batch_size == 1:
            r = int(self._pose[0]) // self._poses_per_row
            raw = self._table_bytes[r : r + 1].copy()  # (1, itemsize)
        else:
            raw = self._table_bytes.take(self._pose // self._poses_per_row, axis=0)  # (B, itemsize)
        return np.frombuffer(raw, dtype=self._table.dtype)

    def _obs_from_rows(self, rows: np.ndarray, keys: tuple[str, ...]) -> Obs:
        """The observation from the agents' gathered table rows (field views) and their counters."""
        obs: Obs = {key: rows[key] for key in keys}  # scan, viewpoint, heading, ..., the targets
        obs["step"] = self._t.copy()  # (B,) int64 actions taken in this episode
        obs["done"] = ~self._active  # (B,) bool finished (STOP or out of steps)
        if self.batch_size == 1:  # a copy of one precomputed row beats the gather
            obs["view_angles"] = VIEW_ANGLES[int(rows["heading_index"][0])][None].copy()  # (1, 36, 2)
        else:
            obs["view_angles"] = view_angles(rows["heading_index"])  # (B, 36, 2) rel. heading, elevation
        obs["instructions"] = self._instr.tolist()  # list of B str
        obs["instr_ids"] = self._ids.tolist()  # list of B str ("" for random starts)
        return obs

    def _info(self) -> Info:
        # "distance": (B,) float64 shortest-path metres to the goal, nan where it is unknown.
        return {"distance": self._dist + self._nan}
