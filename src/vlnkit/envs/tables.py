"""Scans compiled once into flat lookup tables, so a batched env step is a few numpy gathers.

All viewpoints of the compiled scans get one *global* index (scan offset + file index). Per
global viewpoint the tables hold the panoramic candidates (EnvDrop ``make_candidate`` order
and view choice), MatterSim's low-level ``navigableLocations`` for all 12 x 3 discretized
camera poses, and one row of the scan's distance and next-hop matrices.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from vlnkit.envs.geometry import (
    ELEVATIONS,
    HEADINGS,
    NUM_VIEWS,
    direction_angles,
    horizon_units,
    mattersim_relative,
)
from vlnkit.errors import UnknownScanError
from vlnkit.scenes import NavGraph, Scenes


@dataclass(frozen=True, eq=False)
class CompiledTables:
    """Flat per-viewpoint tables of a set of scans (V global viewpoints, K = max degree).

    Candidate slots ``0..K-1`` are real neighbours (``-1``/0 padded); in ``nav_slot`` slot ``K``
    means "the current viewpoint" (navigable index 0) and ``K + 1`` is padding.
    """

    scans: tuple[str, ...]
    graphs: tuple[NavGraph, ...]
    scan_offsets: np.ndarray  # (S+1,) int64 first global index of each scan
    viewpoint_ids: tuple[str, ...]  # (V,) viewpoint id per global index
    vp_scan: np.ndarray  # (V,) int64 scan index
    vp_local: np.ndarray  # (V,) int64 index within its scan's file
    positions: np.ndarray  # (V, 3) float64 camera positions
    included: np.ndarray  # (V,) bool
    cand_viewpoint: np.ndarray  # (V, K) int64 global index of each candidate, -1 pad
    cand_heading: np.ndarray  # (V, K) float64 absolute heading to it, [0, 2pi), 0 pad
    cand_elevation: np.ndarray  # (V, K) float64 absolute elevation to it, 0 pad
    cand_distance: np.ndarray  # (V, K) float64 metres, 0 pad
    cand_view: np.ndarray  # (V, K) int64 view index 0..35 that sees it, -1 pad
    cand_count: np.ndarray  # (V,) int64 number of candidates
    rel_heading: np.ndarray  # (V, 12, K+2) MatterSim rel. heading per camera heading, [-pi, pi)
    rel_elevation: np.ndarray  # (V, 3, K+2) rel. elevation per camera elevation index
    nav_slot: np.ndarray  # (V, 12, 3, L) int8 slots of navigableLocations in order, K+1 pad
    nav_count: np.ndarray  # (V, 12, 3) int64 length of navigableLocations (>= 1)
    dist_flat: np.ndarray  # (sum N*(N+1),) float64 per-scan distance rows, a 0 column appended
    next_hop_flat: np.ndarray  # (sum N*(N+1),) int64 global next hop, -1 none (and appended column)
    row_base: np.ndarray  # (V,) int64 start of a viewpoint's row in dist_flat / next_hop_flat
    unknown_goal_col: np.ndarray  # (V,) int64 the appended column of its scan (goal unknown)
    index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "index", {s: i for i, s in enumerate(self.scans)})

    @property
    def num_viewpoints(self) -> int:
        """Number of global viewpoints V."""
        return len(self.viewpoint_ids)

    @property
    def max_candidates(self) -> int:
        """K, the padded candidate width (max out-degree over the scans, at least 1)."""
        return int(self.cand_viewpoint.shape[1])

    @property
    def max_navigable(self) -> int:
        """L, the padded navigableLocations width (1 + max visible neighbours)."""
        return int(self.nav_slot.shape[-1])

    def scan_index(self, scan: str) -> int:
        """Index of a compiled scan, or a named error."""
        try:
            return self.index[scan]
        except KeyError:
            raise UnknownScanError(
                f"scan {scan!r} is not compiled into these tables ({len(self.scans)} scans)"
            ) from None

    def global_index(self, scan: str, viewpoint: str, *, where: str = "") -> int:
        """Global index of a viewpoint of a compiled scan."""
        s = self.scan_index(scan)
        return int(self.scan_offsets[s]) + self.graphs[s].idx(viewpoint, where=where)

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Shortest-path metres between global viewpoints of the same scan, batched."""
        return self.dist_flat[self.row_base[a] + self.vp_local[b]]

    def next_hop(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Global first hop of a shortest path a -> b (-1 when a == b or unreachable), batched."""
        return self.next_hop_flat[self.row_base[a] + self.vp_local[b]]

    def start_viewpoints(self) -> np.ndarray:
        """Global indices of included viewpoints with at least one candidate (random starts)."""
        return np.flatnonzero(self.included & (self.cand_count > 0))


class Candidates(NamedTuple):
    """One viewpoint's panoramic candidates (views into the tables, length K, padded)."""

    viewpoint: np.ndarray  # (K,) global index, -1 pad
    heading: np.ndarray  # (K,) absolute heading
    elevation: np.ndarray  # (K,) absolute elevation
    distance: np.ndarray  # (K,) metres
    view: np.ndarray  # (K,) view index 0..35, -1 pad
    num: int  # number of real candidates


def viewpoint_candidates(tables: CompiledTables, global_vp: int) -> Candidates:
    """The panoramic candidates of one viewpoint over its 36 views: a table lookup."""
    return Candidates(
        tables.cand_viewpoint[global_vp], tables.cand_heading[global_vp],
        tables.cand_elevation[global_vp], tables.cand_distance[global_vp],
        tables.cand_view[global_vp], int(tables.cand_count[global_vp]),
    )


def navigable_locations(
    tables: CompiledTables, global_vp: int, heading_index: int, elevation_index: int
) -> np.ndarray:
    """MatterSim's navigableLocations global indices at one camera pose (index 0 = itself)."""
    k = tables.max_candidates
    slots = tables.nav_slot[global_vp, heading_index, elevation_index]  # (L,)
    slots = slots[: tables.nav_count[global_vp, heading_index, elevation_index]].astype(np.int64)
    cands = tables.cand_viewpoint[global_vp]
    return np.where(slots == k, global_vp, cands[np.minimum(slots, k - 1)])


def _neighbour_slots(graph: NavGraph) -> tuple[np.ndarray, np.ndarray]:
    """(N, Ks) neighbours in file order (unobstructed from i and included), -1 pad; counts."""
    adj = graph.unobstructed & graph.included[None, :]  # (N, N) MatterSim's adjacentViewpointIndices
    np.fill_diagonal(adj, False)
    rows, cols = np.nonzero(adj)  # (E,) row-major, so columns ascend within a row
    counts = np.bincount(rows, minlength=len(adj))  # (N,)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])  # (N,)
    slots = np.full((len(adj), max(int(counts.max(initial=0)), 1)), -1, dtype=np.int64)
    slots[rows, np.arange(len(rows)) - starts[rows]] = cols
    return slots, counts


def _compile_scan(graph: NavGraph) -> dict[str, np.ndarray]:
    """Candidate and navigable tables of one scan in local indices (slot width Ks)."""
    nb, counts = _neighbour_slots(graph)  # (N, Ks), (N,)
    valid = nb >= 0  # (N, Ks)
    delta = graph.positions[np.maximum(nb, 0)] - graph.positions[:, None, :]  # (N, Ks, 3)
    heading, elevation, dist = direction_angles(delta)  # (N, Ks) each
    tx, ty = horizon_units(delta)  # (N, Ks)
    seen_h, rel_h = mattersim_relative(tx, ty, HEADINGS)  # (N, 12, Ks)
    seen_h &= valid[:, None, :]
    rel_e = elevation[:, None, :] - ELEVATIONS[None, :, None]  # (N, 3, Ks)
    # Angular distance to each of the 36 views (ix = e * 12 + h), EnvDrop's make_candidate.
    ang = np.sqrt(rel_h[:, None] ** 2 + rel_e[:, :, None] ** 2)  # (N, 3, 12, Ks)
    seen = np.broadcast_to(seen_h[:, None], ang.shape).reshape(len(nb), NUM_VIEWS, -1)  # (N, 36, Ks)
    ang = ang.reshape(len(nb), NUM_VIEWS, -1)  # (N, 36, Ks)
    any_seen = seen.any(axis=1)  # (N, Ks)
    best = np.where(any_seen, np.where(seen, ang, np.inf).argmin(axis=1), ang.argmin(axis=1))  # (N, Ks)
    first = np.where(any_seen, seen.argmax(axis=1), NUM_VIEWS)  # (N, Ks) first view that sees it
    first_ang = np.take_along_axis(ang, np.minimum(first, NUM_VIEWS - 1)[:, None], 1)[:, 0]  # (N, Ks)
    first = np.where(valid, first, NUM_VIEWS + 1)
    order = np.lexsort((nb, first_ang, first), axis=-1)  # (N, Ks) EnvDrop insertion order
    # MatterSim navigableLocations per camera pose: stable sort (file order) of visible targets.
    key = np.sqrt(rel_h[:, :, None] ** 2 + rel_e[:, None] ** 2)  # (N, 12, 3, Ks)
    visible = np.broadcast_to(seen_h[:, :, None], key.shape)  # (N, 12, 3, Ks)
    nav = np.argsort(np.where(visible, key, np.inf), axis=-1, kind="stable")  # (N, 12, 3, Ks)
    nav_count = visible.sum(axis=-1)  # (N, 12, 3)
    inverse = np.argsort(order, axis=-1)  # file slot -> EnvDrop slot
    nav = np.take_along_axis(inverse[:, None, None, :], nav, axis=-1)  # (N, 12, 3, Ks)
    take = lambda a: np.take_along_axis(a, order, axis=-1)  # noqa: E731
    return {
        "nb": take(nb), "heading": take(heading), "elevation": take(elevation),
        "distance": take(dist), "view": take(best), "count": counts,
        "rel_heading": np.take_along_axis(rel_h, order[:, None, :], axis=-1),
        "rel_elevation": np.take_along_axis(rel_e, order[:, None, :], axis=-1),
        "nav": nav, "nav_count": nav_count,
    }


def _pad(a: np.ndarray, width: int, value: float) -> np.ndarray:
    """Pad the last axis of ``a`` to ``width`` with ``value``."""
    extra = width - a.shape[-1]
    return np.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, extra)], constant_values=value)


def _globalize(part: dict[str, np.ndarray], offset: int, k: int, width: int) -> dict[str, np.ndarray]:
    """One scan's tables padded to K candidates and L navigable entries, in global indices."""
    nb = _pad(part["nb"], k, -1)  # (N, K)
    valid = nb >= 0  # (N, K)
    out = {"cand_viewpoint": np.where(valid, nb + offset, -1), "cand_count": part["count"]}
    out["cand_view"] = np.where(valid, _pad(part["view"], k, -1), -1)
    for name in ("heading", "elevation", "distance"):
        out[f"cand_{name}"] = np.where(valid, _pad(part[name], k, 0.0), 0.0)
    rel_h = np.where(valid[:, None], _pad(part["rel_heading"], k, 0.0), 0.0)  # (N, 12, K)
    rel_h = np.where(rel_h >= np.pi, rel_h - 2 * np.pi, rel_h)  # atan2 gives (-pi, pi]
    out["rel_heading"] = _pad(rel_h, k + 2, 0.0)  # (N, 12, K+2)
    rel_e = np.where(valid[:, None], _pad(part["rel_elevation"], k, 0.0), 0.0)  # (N, 3, K)
    out["rel_elevation"] = _pad(rel_e, k + 2, 0.0)  # (N, 3, K+2)
    nav, count = part["nav"], part["nav_count"]  # (N, 12, 3, Ks), (N, 12, 3)
    nav = np.where(np.arange(nav.shape[-1]) < count[..., None], nav, k + 1)
    nav = np.concatenate([np.full((*nav.shape[:-1], 1), k), nav], axis=-1)  # index 0: itself
    out["nav_slot"] = _pad(nav[..., :width], width, k + 1).astype(np.int8)  # (N, 12, 3, L)
    out["nav_count"] = 1 + count
    return out


def _distance_rows(graph: NavGraph, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """The scan's distance and global next-hop matrices with one appended column, flattened."""
    n = graph.num_viewpoints
    dist = np.concatenate([graph.distances, np.zeros((n, 1))], axis=1)  # (N, N+1)
    hop = graph.next_hop.astype(np.int64)
    hop = np.where(hop >= 0, hop + offset, -1)
    hop = np.concatenate([hop, np.full((n, 1), -1, dtype=np.int64)], axis=1)  # (N, N+1)
    return dist.ravel(), hop.ravel()


def _assemble(scans: Sequence[str], graphs: Sequence[NavGraph], parts: list[dict[str, np.ndarray]]
              ) -> CompiledTables:
    """Pad every scan's tables to the common widths and concatenate them."""
    k = max(p["nb"].shape[1] for p in parts)
    width = 1 + max(int(p["nav_count"].max(initial=0)) for p in parts)
    sizes = np.array([g.num_viewpoints for g in graphs], dtype=np.int64)  # (S,)
    offsets = np.concatenate([[0], np.cumsum(sizes)])  # (S+1,)
    padded = [_globalize(p, int(o), k, width) for p, o in zip(parts, offsets, strict=False)]
    arrays = {name: np.concatenate([p[name] for p in padded]) for name in padded[0]}
    rows = [_distance_rows(g, int(o)) for g, o in zip(graphs, offsets, strict=False)]
    row_len = np.repeat(sizes + 1, sizes)  # (V,)
    local = np.concatenate([np.arange(n) for n in sizes])  # (V,)
    scan_of = np.repeat(np.arange(len(graphs)), sizes)  # (V,)
    dist_offsets = np.concatenate([[0], np.cumsum(sizes * (sizes + 1))])[:-1]  # (S,)
    return CompiledTables(
        scans=tuple(scans), graphs=tuple(graphs), scan_offsets=offsets,
        viewpoint_ids=tuple(v for g in graphs for v in g.viewpoints),
        vp_scan=scan_of, vp_local=local,
        positions=np.concatenate([g.positions for g in graphs]),
        included=np.concatenate([g.included for g in graphs]),
        dist_flat=np.concatenate([r[0] for r in rows]),
        next_hop_flat=np.concatenate([r[1] for r in rows]),
        row_base=dist_offsets[scan_of] + local * row_len, unknown_goal_col=row_len - 1,
        **{name: a.astype(np.int64) if name.endswith("count") else a for name, a in arrays.items()},
    )


def compile_tables(scenes: Scenes, scans: Iterable[str]) -> CompiledTables:
    """Compile the given scans (in the given order, duplicates dropped) into flat tables."""
    names = list(dict.fromkeys(scans))
    if not names:
        raise UnknownScanError("no scans to compile")
    graphs = [scenes[s] for s in names]
    return _assemble(names, graphs, [_compile_scan(g) for g in graphs])
