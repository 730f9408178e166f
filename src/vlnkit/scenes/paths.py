"""Sample R2R-like reference paths on a house's nav-graph: shortest paths of 4-7 edges, 5-20 m."""

from __future__ import annotations

import numpy as np

from vlnkit.scenes.graph import NavGraph


def path_hops(graph: NavGraph) -> np.ndarray:
    """(N, N) number of edges of the shortest (by length) path i -> j; -1 when unreachable."""
    n = graph.num_viewpoints
    hops = np.full((n, n), -1, dtype=np.int64)
    np.fill_diagonal(hops, 0)
    # Walking next_hop from every source at once: after k rounds, cur[i, j] is k hops along.
    target = np.tile(np.arange(n), (n, 1))  # (N, N) target[i, j] = j
    cur = target.T.copy()  # (N, N) current node of the walk i -> j, starting at i
    for k in range(1, n):
        moving = (cur != target) & (cur >= 0)
        if not moving.any():
            break
        nxt = graph.next_hop[cur.clip(0), target]  # (N, N)
        cur = np.where(moving, nxt, cur)
        arrived = moving & (cur == target)
        hops[arrived] = k
    return hops


def sample_paths(
    graph: NavGraph,
    rng: np.random.Generator,
    count: int,
    *,
    min_edges: int = 4,
    max_edges: int = 7,
    min_length: float = 5.0,
    max_length: float = 20.0,
) -> list[list[int]]:
    """Up to ``count`` distinct shortest paths whose edge count and length fit the R2R ranges."""
    hops = path_hops(graph)
    d = graph.distances
    ok = (hops >= min_edges) & (hops <= max_edges) & (d >= min_length) & (d <= max_length)
    ok &= graph.included[:, None] & graph.included[None, :]
    pairs = np.argwhere(ok)  # (P, 2)
    if len(pairs) == 0:
        return []
    picks = rng.permutation(len(pairs))[: min(count, len(pairs))]
    return [graph.shortest_path(int(pairs[p, 0]), int(pairs[p, 1])) for p in sorted(picks.tolist())]
