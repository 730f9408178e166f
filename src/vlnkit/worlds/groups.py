"""Reference paths in groups that share a start: worlds where only the instruction names the goal."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vlnkit.scenes.graph import NavGraph
from vlnkit.scenes.paths import path_hops

MAX_CANDIDATE_GOALS = 64  # goals tried per start (in a seeded order): bounds the search in long-path worlds


def _far_set(goals: Sequence[int], far: np.ndarray, k: int, chosen: tuple[int, ...] = ()) -> tuple[int, ...]:
    """The first ``k`` goals (in the given order) pairwise far apart; () when there are none."""
    if len(chosen) == k:
        return chosen
    for i, g in enumerate(goals):
        if all(far[g, c] for c in chosen):
            found = _far_set(goals[i + 1 :], far, k, (*chosen, g))
            if found:
                return found
    return ()


def sample_path_groups(
    graph: NavGraph,
    rng: np.random.Generator,
    groups: int,
    k: int,
    *,
    min_separation: float,
    storeys: np.ndarray | None = None,
    min_edges: int = 4,
    max_edges: int = 7,
    min_length: float = 5.0,
    max_length: float = 20.0,
) -> list[list[int]]:
    """Up to ``groups`` x ``k`` shortest paths, ``k`` per start, goals pairwise > ``min_separation`` apart.

    The separation is the straight-line distance between the goal viewpoints. It is a lower bound
    of every path distance (nav-graph or occupancy geodesic), so with ``min_separation`` = 2 x the
    success radius no stop counts as success for two goals of one group, whichever rule scores it.
    Starts are tried in a seeded order; a start with fewer than ``k`` such goals is skipped. With
    ``storeys`` ((N,) storey per viewpoint), a path must stay on its start's storey (R2R-CE keeps
    single-storey episodes only, so every group stays whole there). Paths come group by group.
    """
    hops = path_hops(graph)
    d = graph.distances
    ok = (hops >= min_edges) & (hops <= max_edges) & (d >= min_length) & (d <= max_length)
    ok &= graph.included[:, None] & graph.included[None, :]
    pos = graph.positions  # (N, 3)
    far = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1) > min_separation  # (N, N)
    out: list[list[int]] = []
    for start in rng.permutation(graph.num_viewpoints).tolist():
        if len(out) == groups * k:
            break
        goals = rng.permutation(np.flatnonzero(ok[start])).tolist()
        paths = {g: graph.shortest_path(start, g) for g in goals[:MAX_CANDIDATE_GOALS]}
        if storeys is not None:
            paths = {g: p for g, p in paths.items() if (storeys[p] == storeys[start]).all()}
        out += [paths[g] for g in _far_set(list(paths), far, k)]
    return out
