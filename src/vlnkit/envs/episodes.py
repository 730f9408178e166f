"""Episodes resolved once into global-index arrays, so a reset is a few array assignments."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vlnkit.datasets.episode import Episode
from vlnkit.envs.geometry import snap_heading
from vlnkit.envs.tables import CompiledTables
from vlnkit.errors import ConfigError


@dataclass(frozen=True)
class ResolvedEpisodes:
    """E episodes as arrays over the compiled tables."""

    start: np.ndarray  # (E,) int64 global start viewpoint
    goal: np.ndarray  # (E,) int64 global goal viewpoint, -1 when unknown
    heading_index: np.ndarray  # (E,) int64 start heading snapped to 0..11
    instruction: np.ndarray  # (E,) object: str
    instr_id: np.ndarray  # (E,) object: str

    def __len__(self) -> int:
        return len(self.start)

    def take(self, rows: np.ndarray) -> ResolvedEpisodes:
        """The episodes at ``rows``, in that order."""
        return ResolvedEpisodes(self.start[rows], self.goal[rows], self.heading_index[rows],
                                self.instruction[rows], self.instr_id[rows])


def _object_array(values: Sequence[str]) -> np.ndarray:
    """A 1-D object array of str (``np.array`` would make a fixed-width unicode array)."""
    out = np.empty(len(values), dtype=object)
    out[:] = list(values)
    return out


def resolve_episodes(tables: CompiledTables, episodes: Sequence[Episode]) -> ResolvedEpisodes:
    """Look up every episode's start and goal, raising a named error for a bad one."""
    start = np.empty(len(episodes), dtype=np.int64)
    goal = np.full(len(episodes), -1, dtype=np.int64)
    for i, ep in enumerate(episodes):
        where = f"episode {ep.instr_id!r}"
        start[i] = tables.global_index(ep.scan, ep.start, where=where)
        if ep.goal is not None:
            goal[i] = tables.global_index(ep.scan, ep.goal, where=where)
    reachable = np.isfinite(tables.distance(start, np.maximum(goal, 0))) | (goal < 0)
    if not reachable.all():
        bad = episodes[int(np.argmin(reachable))]
        raise ConfigError(
            f"episode {bad.instr_id!r}: goal {bad.goal!r} is unreachable from start "
            f"{bad.start!r} in scan {bad.scan!r}"
        )
    return ResolvedEpisodes(
        start=start, goal=goal,
        heading_index=snap_heading(np.array([ep.heading for ep in episodes], dtype=np.float64)),
        instruction=_object_array([ep.instruction for ep in episodes]),
        instr_id=_object_array([ep.instr_id for ep in episodes]),
    )
