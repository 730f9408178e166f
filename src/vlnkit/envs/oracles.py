"""Continuous oracles (shortest-path and LAW waypoint) and the blind look-ahead copy of an agent (the Geist).

Both oracles walk the backend's greedy geodesic follower (``FollowerBackend.follower_actions``):

- ``shortest`` (VLN-CE's ShortestPathFollower sensor) heads for the goal;
- ``law`` (Raychaudhuri et al. 2021, LAW-VLNCE's language-aligned waypoint sensor) heads for
  the next reference waypoint not yet reached (``episode.continuous.reference_path``, the start
  dropped), then for the goal. A waypoint counts as reached within ``LAW_REACH`` metres
  (Euclidean); reaching one moves the target on to the next.

The oracle's per-agent state is ``progress`` (B,), the index of the waypoint being headed for
(always 0 for ``shortest``), passed in and returned, so a copy can run ahead without touching
the agent's.

:func:`geist_targets` is INTUIT-VLNCE's Geist (Gulmamedov 2023, Sec. 3.8): a blind copy of
each agent -- positions, headings and the oracle's progress, no camera -- placed at the agent's
pose, follows the oracle for I steps through the backend's collision-aware ``move``; its I
actions are the intuition targets. The env is not stepped and nothing is rendered.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vlnkit.datasets.episode import Episode
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.backend import ContinuousBackend, Floor, FollowerBackend
from vlnkit.scenes.procedural.coords import habitat_to_matterport

ORACLES = ("shortest", "law")
LAW_REACH = 0.5  # metres: a LAW waypoint within this distance counts as reached
STOP, FORWARD, LEFT, RIGHT = 0, 1, 2, 3
NO_TARGET = -100  # a look-ahead step after the copy stopped (the losses' IGNORE index)
MEMO_LIMIT = 2_000_000  # memoized follower answers kept (cleared when full)


def oracle_waypoints(kind: str, episode: Episode) -> np.ndarray:
    """(R, 2) Matterport x, y the oracle heads for in turn; the last is the goal."""
    if kind not in ORACLES:
        raise ConfigError(f"oracle: expected one of {', '.join(ORACLES)}, got {kind!r}")
    info = episode.continuous
    if info is None:
        raise DataFormatError(
            "not a continuous (VLN-CE) episode", record=episode.instr_id, field="continuous"
        )
    goal = np.array(habitat_to_matterport(info.goal_position)[:2])
    if kind == "shortest" or len(info.reference_path) < 2:
        return goal[None]
    mids = np.array([habitat_to_matterport(p)[:2] for p in info.reference_path[1:-1]]).reshape(-1, 2)
    return np.concatenate([mids, goal[None]])  # (R, 2)


class ContinuousOracle:
    """The next oracle action of B agents toward their waypoints (``start`` sets them per batch)."""

    def __init__(self, kind: str, backend: ContinuousBackend, keys: Sequence[Floor]) -> None:
        if kind not in ORACLES:
            raise ConfigError(f"oracle: expected one of {', '.join(ORACLES)}, got {kind!r}")
        if not isinstance(backend, FollowerBackend):
            raise ConfigError(
                f"oracle {kind!r}: the backend {type(backend).__name__} has no follower_actions"
            )
        self.kind, self.backend, self.keys = kind, backend, list(keys)
        self.points: list[np.ndarray] = []
        self._memo: dict[tuple[float, ...], int] = {}
        self.calls = self.misses = 0  # follower queries and those the memo did not answer

    def start(self, episodes: Sequence[Episode]) -> np.ndarray:
        """Set each agent's waypoints from its episode; the initial (B,) progress (zeros)."""
        self.points = [oracle_waypoints(self.kind, ep) for ep in episodes]
        return np.zeros(len(episodes), dtype=np.int64)

    def advance(self, xy: np.ndarray, progress: np.ndarray) -> np.ndarray:
        """(B,) progress after skipping every waypoint already within LAW_REACH (never past the goal)."""
        out = progress.copy()
        for b, pts in enumerate(self.points):
            while out[b] < len(pts) - 1 and np.hypot(*(pts[out[b]] - xy[b])) < LAW_REACH:
                out[b] += 1
        return out

    def actions(
        self,
        floors: np.ndarray,
        xy: np.ndarray,
        heading: np.ndarray,
        progress: np.ndarray,
        running: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(B,) actions (STOP for agents not running) and the (B,) progress after them."""
        if len(self.points) != len(xy):
            raise ConfigError(f"oracle: {len(self.points)} agents started, asked for {len(xy)}")
        prog = self.advance(xy, progress)
        out = np.zeros(len(xy), dtype=np.int64)
        ask = np.flatnonzero(running)  # (R,)
        while len(ask):
            target = np.array([self.points[b][prog[b]] for b in ask]).reshape(-1, 2)  # (R, 2)
            out[ask] = self._follow(floors[ask], xy[ask], heading[ask], target)
            # an intermediate waypoint the follower stops at (unreachable, or no step gains): skip it
            again = np.array([out[b] == STOP and prog[b] < len(self.points[b]) - 1 for b in ask], dtype=bool)
            prog[ask[again]] += 1
            ask = ask[again]
        return out, prog

    def _follow(
        self, floors: np.ndarray, xy: np.ndarray, heading: np.ndarray, target: np.ndarray
    ) -> np.ndarray:
        """(R,) follower actions, memoized on the exact (floor, pose, target): the follower is a pure
        function of them, and a look-ahead copy walks the poses the agent reaches next."""
        keys = [
            (int(f), *map(float, p), float(h), *map(float, g))
            for f, p, h, g in zip(floors, xy, heading, target, strict=True)
        ]
        out = np.array([self._memo.get(k, -1) for k in keys], dtype=np.int64)  # (R,)
        miss = np.flatnonzero(out < 0)
        self.calls, self.misses = self.calls + len(keys), self.misses + len(miss)
        for m in np.unique(floors[miss]).tolist():
            sel = miss[floors[miss] == m]
            out[sel] = self.backend.follower_actions(self.keys[m], xy[sel], heading[sel], target[sel])
        if len(self._memo) > MEMO_LIMIT:
            self._memo.clear()
        self._memo.update((keys[i], int(out[i])) for i in miss.tolist())
        return out


def apply_actions(
    backend: ContinuousBackend,
    keys: Sequence[Floor],
    floors: np.ndarray,
    xy: np.ndarray,
    heading: np.ndarray,
    actions: np.ndarray,
    forward_step: float,
    turn_angle: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (B, 2), (B,) after ``actions`` (as ContinuousEnv moves: turn, or walk with collisions)."""
    turn = np.where(actions == LEFT, -1.0, np.where(actions == RIGHT, 1.0, 0.0))  # (B,)
    heading = (heading + turn * turn_angle) % (2 * np.pi)
    xy = xy.copy()
    walk = np.flatnonzero(actions == FORWARD)  # (W,)
    for m in np.unique(floors[walk]).tolist():
        rows = walk[floors[walk] == m]
        xy[rows], _ = backend.move(keys[m], xy[rows], heading[rows], forward_step)
    return xy, heading


def geist_targets(
    env: Any, oracle: ContinuousOracle, obs: dict[str, Any], progress: np.ndarray, steps: int
) -> np.ndarray:
    """(B, steps) the oracle's next ``steps`` actions from each agent's pose, walked by a blind copy.

    Column 0 is the oracle's action now; after the copy's STOP the rest are NO_TARGET, and agents
    already done get NO_TARGET throughout. ``env`` (a ContinuousEnv) is read, never stepped.
    """
    if steps < 1:
        raise ConfigError(f"intuition steps: expected I >= 1, got {steps!r}")
    inner = env.unwrapped
    floors = np.asarray(obs["scan"], dtype=np.int64)  # (B,)
    xy = np.asarray(obs["position"], dtype=np.float64)[:, :2].copy()  # (B, 2) the copy's own pose
    heading = np.asarray(obs["heading"], dtype=np.float64).copy()  # (B,)
    running = ~np.asarray(obs["done"], dtype=bool)  # (B,)
    prog = progress.copy()
    out = np.full((len(xy), steps), NO_TARGET, dtype=np.int64)  # (B, I)
    for i in range(steps):
        a, prog = oracle.actions(floors, xy, heading, prog, running)
        out[running, i] = a[running]
        running = running & (a != STOP)
        if not running.any():
            break
        xy, heading = apply_actions(
            inner.backend,
            inner.keys,
            floors,
            xy,
            heading,
            np.where(running, a, STOP),
            inner.config.forward_step,
            inner.config.turn_angle,
        )
    return out
