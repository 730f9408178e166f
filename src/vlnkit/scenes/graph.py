"""A scan's navigation graph compiled into flat arrays: positions, edges, all-pairs distances."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from vlnkit.errors import UnknownViewpointError

NO_HOP = -1  # next_hop entry where the target is unreachable (or the node itself)


@dataclass(frozen=True, eq=False)
class NavGraph:
    """One Matterport scan: viewpoints in file order, their geometry, and the navigation graph.

    Indices follow the connectivity file's order (so ``unobstructed[i, j]`` is the file's
    ``data[i]["unobstructed"][j]``). Viewpoints that are not ``included`` keep their index but
    have no edges and infinite distances to everything else.
    """

    scan: str
    viewpoints: tuple[str, ...]
    positions: np.ndarray  # (N, 3) float64, camera position (pose[3], pose[7], pose[11])
    heights: np.ndarray  # (N,) float64, camera height above the floor
    included: np.ndarray  # (N,) bool
    unobstructed: np.ndarray  # (N, N) bool, as in the file (directed, not yet masked)
    distances: np.ndarray  # (N, N) float64 shortest-path metres, inf when unreachable
    next_hop: np.ndarray  # (N, N) int32 first viewpoint on a shortest path i -> j, NO_HOP if none
    indptr: np.ndarray  # (N+1,) int64 CSR adjacency of the navigation graph
    indices: np.ndarray  # (E2,) int32 neighbour index per directed edge
    weights: np.ndarray  # (E2,) float64 Euclidean edge length per directed edge
    index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "index", {v: i for i, v in enumerate(self.viewpoints)})

    @property
    def num_viewpoints(self) -> int:
        """Number of viewpoints in the file, included or not."""
        return len(self.viewpoints)

    @property
    def num_edges(self) -> int:
        """Number of undirected navigation edges."""
        return len(self.indices) // 2

    def idx(self, viewpoint: str, *, where: str = "") -> int:
        """Index of a viewpoint id, raising a named error when it is not in this scan."""
        try:
            return self.index[viewpoint]
        except KeyError:
            loc = f"{where}: " if where else ""
            raise UnknownViewpointError(
                f"{loc}viewpoint {viewpoint!r} is not in scan {self.scan!r}"
            ) from None

    def neighbors(self, i: int) -> np.ndarray:
        """Indices of the viewpoints joined to ``i`` by an edge, ascending."""
        return self.indices[self.indptr[i] : self.indptr[i + 1]]

    def has_edge(self, i: int, j: int) -> bool:
        """Whether viewpoints ``i`` and ``j`` are joined by a navigation edge."""
        nb = self.neighbors(i)
        k = np.searchsorted(nb, j)
        return bool(k < len(nb) and nb[k] == j)

    def edge_weight(self, i: int, j: int) -> float:
        """Length of the edge ``i``-``j`` in metres (KeyError when there is none)."""
        lo, hi = self.indptr[i], self.indptr[i + 1]
        k = lo + int(np.searchsorted(self.indices[lo:hi], j))
        if k >= hi or self.indices[k] != j:
            raise KeyError((self.viewpoints[i], self.viewpoints[j]))
        return float(self.weights[k])

    def shortest_path(self, i: int, j: int) -> list[int]:
        """Viewpoint indices of a shortest path from ``i`` to ``j`` (both ends included)."""
        if i == j:
            return [i]
        if self.next_hop[i, j] == NO_HOP:
            raise UnknownViewpointError(
                f"scan {self.scan!r}: {self.viewpoints[j]!r} is unreachable "
                f"from {self.viewpoints[i]!r}"
            )
        path = [i]
        while path[-1] != j:
            path.append(int(self.next_hop[path[-1], j]))
        return path


def compile_graph(
    scan: str,
    viewpoints: tuple[str, ...],
    positions: np.ndarray,
    heights: np.ndarray,
    included: np.ndarray,
    unobstructed: np.ndarray,
) -> NavGraph:
    """Build edges (unobstructed, both ends included, Euclidean weight) and all-pairs tables."""
    adjacency = unobstructed & included[:, None] & included[None, :]
    adjacency = adjacency | adjacency.T  # the official loaders build an undirected graph
    np.fill_diagonal(adjacency, False)
    rows, cols = np.nonzero(adjacency)
    deltas = positions[rows] - positions[cols]
    lengths = np.sqrt((deltas**2).sum(axis=1))
    n = len(viewpoints)
    sparse = csr_matrix((lengths, (rows, cols)), shape=(n, n))
    sparse.sort_indices()
    dist, pred = shortest_path(sparse, method="D", directed=False, return_predecessors=True)
    # pred[j, i] is the node before i on a shortest path j -> i: the first hop of i -> j.
    next_hop = pred.T.astype(np.int32)
    next_hop[next_hop < 0] = NO_HOP
    return NavGraph(
        scan=scan,
        viewpoints=viewpoints,
        positions=positions,
        heights=heights,
        included=included,
        unobstructed=unobstructed,
        distances=dist,
        next_hop=next_hop,
        indptr=sparse.indptr.astype(np.int64),
        indices=sparse.indices.astype(np.int32),
        weights=sparse.data.astype(np.float64),
    )
