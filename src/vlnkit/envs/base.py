"""The batched discrete navigation env: Gymnasium's reset/step contract over B agents.

Public ``reset``/``step`` are defined once here around the private ``_reset``/``_step``;
subclasses supply the action space (``_check_actions``, ``_move``, ``_build_obs``). All
per-agent state lives in preallocated (B,) arrays, the camera pose of agent b as one integer
``pose = (viewpoint * 12 + heading_index) * 3 + elevation_index``; no step, reset or
observation loops over the batch in Python.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from vlnkit.datasets.episode import Episode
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

Obs = dict[str, Any]
Info = dict[str, Any]
VIEW_ANGLES = view_angle_table()  # (12, 36, 2) view heading relative to the agent, view elevation
_VIEW_ANGLE_ROWS = VIEW_ANGLES.reshape(NUM_HEADINGS, -1)  # (12, 72): .take(axis=0) is the fast gather
_LEVEL = 1  # elevation index of a level camera
NUM_POSES = NUM_HEADINGS * NUM_ELEVATIONS  # camera poses per viewpoint; pose = (vp * 12 + h) * 3 + e
BASE_KEYS = ("scan", "viewpoint", "heading", "elevation", "view_index", "step", "done",
             "view_angles", "instructions", "instr_ids")  # in every env's observation
_RESET_KEYS = frozenset({"episodes", "mask", "starts", "headings", "heading_indices"})


@dataclass(frozen=True)
class EnvConfig:
    """Settings shared by every batched nav env."""

    batch_size: int = 64  # B, the number of agents stepped together
    max_steps: int = 30  # an agent is truncated once it has taken this many actions
    seed: int | None = None  # seeds ``env.np_random`` (episode shuffling, ``sample_starts``)
    shuffle: bool = False  # draw the env's episodes in a seeded random order each epoch

    def __post_init__(self) -> None:
        for name in ("batch_size", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"EnvConfig.{name}: expected a positive integer, got {value!r}")


@dataclass(frozen=True)
class EnvState:
    """What an observation builder sees: the agents' poses and their action targets."""

    tables: CompiledTables
    viewpoint: np.ndarray  # (B,) int64 global viewpoint index
    heading_index: np.ndarray  # (B,) int64 0..11
    elevation_index: np.ndarray  # (B,) int64 0..2
    target_prefix: str  # observation key prefix of the targets: "candidate" or "navigable"
    target_viewpoint: np.ndarray  # (B, T) int64 global index of each action target, -1 pad
    target_view: np.ndarray  # (B, T) int64 view index 0..35 showing it, -1 pad
    target_rel_heading: np.ndarray  # (B, T) float64 relative to the agent's heading
    target_rel_elevation: np.ndarray  # (B, T) float64 relative to the agent's elevation
    target_mask: np.ndarray  # (B, T) bool real targets


class ObservationBuilder(Protocol):
    """A pluggable part of the observation (view features, objects, text, ...)."""

    def build(self, state: EnvState) -> dict[str, np.ndarray]:
        """Arrays to add to the observation dict, each with leading dimension B."""
        ...


def view_angles(heading_index: np.ndarray) -> np.ndarray:
    """(B, 36, 2): per agent, each view's heading relative to the agent's, and its elevation."""
    return _VIEW_ANGLE_ROWS.take(heading_index, axis=0).reshape(-1, 36, 2)


def _as_index_array(value: Any, n: int, name: str, high: int) -> np.ndarray:
    """An (n,) int64 array with values in [0, high), or a ConfigError naming ``name``."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iu" or arr.shape != (n,):
        raise ConfigError(f"reset option {name!r}: expected {n} integers, got {arr.dtype} {arr.shape}")
    if n and arr.astype(np.int64, copy=False).view(np.uint64).max() >= high:  # negatives wrap high
        raise ConfigError(f"reset option {name!r}: values must lie in [0, {high})")
    return arr.astype(np.int64, copy=False)


class BatchedNavEnv:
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
        self._seed(seed)
        self._started = False

    @property
    def batch_size(self) -> int:
        """B, the number of agents."""
        return self.config.batch_size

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
        self._traj_len = np.zeros(b, dtype=np.int64)  # (B,) entries recorded
        self._instr = np.full(b, "", dtype=object)  # (B,) str
        self._ids = np.full(b, "", dtype=object)  # (B,) str
        self._has_text = np.zeros(b, dtype=bool)  # (B,) started from an episode (not a random start)
        self._n_text = 0  # number of such agents
        self._rows = np.arange(b)  # (B,)
        self._pose_row_base = np.repeat(self.tables.row_base, NUM_POSES)  # (V*36,) distance row per pose

    def _seed(self, seed: int | None) -> None:
        """Reseed ``np_random`` and restart the episode order from the beginning."""
        self.np_random = np.random.default_rng(seed)
        self._order = self._new_order()
        self._cursor = 0
        self.epoch = 0

    def _new_order(self) -> np.ndarray:
        n = len(self.episodes)
        return self.np_random.permutation(n) if self.config.shuffle else np.arange(n)

    # ----------------------------------------------------------------- public contract

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[Obs, Info]:
        """Start new episodes (all agents, or those in ``options["mask"]``)."""
        if seed is not None:
            self._seed(seed)
        self._reset(dict(options or {}))
        self._started = True
        return self._observe(), self._info()

    def step(self, actions: Any) -> tuple[Obs, np.ndarray, np.ndarray, np.ndarray, Info]:
        """Apply one action per agent; finished agents ignore theirs and stay put."""
        if not self._started:
            raise ConfigError("call reset() before step()")
        reward = self._step(self._check_actions(actions))
        return self._observe(), reward, self._term.copy(), self._trunc.copy(), self._info()

    def observe(self) -> Obs:
        """The observation of the current state (what the last reset/step returned)."""
        return self._observe()

    def truncate(self, mask: np.ndarray) -> None:
        """Mark running agents in ``mask`` as truncated (used by time-limit wrappers)."""
        self._trunc |= np.asarray(mask, dtype=bool) & ~self._term
        self._active = ~(self._term | self._trunc)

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

    def random_actions(self, rng: np.random.Generator) -> np.ndarray:
        """Uniformly random valid actions for all agents (STOP included)."""
        return self.actions_from_uniform(rng.random((self.batch_size, 3)))

    def actions_from_uniform(self, u: np.ndarray) -> np.ndarray:
        """Map (B, 3) uniforms in [0, 1) to valid actions (agent b's action depends on u[b] only)."""
        raise NotImplementedError

    @property
    def unwrapped(self) -> BatchedNavEnv:
        """This env (wrappers return the env they wrap)."""
        return self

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

    @property
    def done(self) -> np.ndarray:
        """(B,) agents that have stopped or been truncated."""
        return ~self._active

    # ----------------------------------------------------------------- reset

    def _reset(self, options: dict[str, Any]) -> None:
        unknown = set(options) - _RESET_KEYS
        if unknown:
            raise ConfigError(f"unknown reset option(s) {sorted(unknown)}; known: {sorted(_RESET_KEYS)}")
        idx = self._mask_rows(options.get("mask"))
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

    def _mask_rows(self, mask: Any) -> np.ndarray:
        """Agent indices selected by an optional (B,) bool mask."""
        if mask is None:
            return self._rows
        m = np.asarray(mask)
        if m.dtype != bool or m.shape != (self.batch_size,):
            raise ConfigError(
                f"reset option 'mask': expected ({self.batch_size},) bool, got {m.dtype} {m.shape}"
            )
        if not self._started and not m.all():
            raise ConfigError("the first reset must start every agent (mask all True or no mask)")
        return np.flatnonzero(m)

    def _next_rows(self, n: int) -> np.ndarray:
        """Indices of the next n episodes of the env's list, cycling through epochs."""
        total = len(self.episodes)
        if total == 0:
            raise ConfigError("this env has no episodes: pass options={'episodes': ...} or {'starts': ...}")
        out = []
        while n > 0:
            take = min(n, total - self._cursor)
            out.append(self._order[self._cursor : self._cursor + take])
            self._cursor += take
            n -= take
            if self._cursor == total:
                self._cursor, self.epoch, self._order = 0, self.epoch + 1, self._new_order()
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)

    def _per_agent(self, options: dict[str, Any], key: str, idx: np.ndarray) -> Any:
        """An option given either per reset agent (len n) or per agent (len B)."""
        value = np.asarray(options[key])
        if value.ndim == 1 and len(value) == self.batch_size != len(idx):
            return value[idx]
        return value

    def _start_random(self, idx: np.ndarray, options: dict[str, Any]) -> None:
        """Random-start episodes: given start viewpoints and headings, goal unknown."""
        n, t = len(idx), self.tables
        starts = _as_index_array(self._per_agent(options, "starts", idx), n, "starts", t.num_viewpoints)
        heads = self._start_headings(options, idx)
        self._goal[idx] = -1
        self._goal_col[idx] = t.unknown_goal_col[starts]
        self._dist[idx] = 0.0
        self._nan[idx] = math.nan
        if self._n_text:  # skipped when no agent holds an instruction (random-start workloads)
            self._instr[idx] = ""
            self._ids[idx] = ""
            self._has_text[idx] = False
            self._n_text = int(self._has_text.sum())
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
        known = eps.goal >= 0  # (n,)
        col = np.where(known, t.vp_local[np.maximum(eps.goal, 0)], t.unknown_goal_col[eps.start])
        self._goal[idx] = eps.goal
        self._goal_col[idx] = col
        self._dist[idx] = t.dist_flat[t.row_base[eps.start] + col]
        self._nan[idx] = np.where(known, 0.0, math.nan)
        self._instr[idx] = eps.instruction
        self._ids[idx] = eps.instr_id
        self._has_text[idx] = True
        self._n_text = int(self._has_text.sum())
        self._begin(idx, (eps.start * NUM_HEADINGS + eps.heading_index) * NUM_ELEVATIONS + _LEVEL)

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

    def _check_actions(self, actions: Any) -> np.ndarray:
        """Validated int64 actions (bad ones raise ConfigError naming the agent)."""
        raise NotImplementedError

    def _move(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Update ``_pose`` of the active agents; return (B,) bool: those that did not STOP."""
        raise NotImplementedError

    def _step(self, actions: np.ndarray) -> np.ndarray:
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
        self._traj[self._rows, self._traj_len] = self._pose
        self._traj_len += moved
        return reward

    # ----------------------------------------------------------------- observations

    def _build_obs(self) -> tuple[Obs, EnvState | None]:
        """The observation dict, and the builders' state when there are builders."""
        raise NotImplementedError

    def _common_obs(self, vp: np.ndarray, h: np.ndarray, e: np.ndarray) -> Obs:
        """The keys every env's observation has (BASE_KEYS), for poses (vp, h, e)."""
        return {
            "scan": self.tables.vp_scan[vp],  # (B,) int64 index into tables.scans
            "viewpoint": vp,  # (B,) int64 global viewpoint index (tables.viewpoint_ids)
            "heading": HEADINGS[h],  # (B,) float64 radians, clockwise from +y, k * pi/6
            "elevation": ELEVATIONS[e],  # (B,) float64 radians, -pi/6, 0 or pi/6
            "view_index": e * NUM_HEADINGS + h,  # (B,) int64 0..35 the agent looks through
            "step": self._t.copy(),  # (B,) int64 actions taken in this episode
            "done": ~self._active,  # (B,) bool finished (STOP or out of steps)
            "view_angles": view_angles(h),  # (B, 36, 2) each view's heading rel. to agent, elevation
            "instructions": self._instr.tolist(),  # list of B str
            "instr_ids": self._ids.tolist(),  # list of B str ("" for random starts)
        }

    def _observe(self) -> Obs:
        obs, state = self._build_obs()
        if state is not None:
            for builder in self.builders:
                obs.update(builder.build(state))
        return obs

    def _info(self) -> Info:
        # "distance": (B,) float64 shortest-path metres to the goal, nan where it is unknown.
        return {"distance": self._dist + self._nan}
