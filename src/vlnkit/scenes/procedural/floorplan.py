"""Storey floor plans: a hallway strip with rows of rooms along it and end rooms, on a 5 cm grid.

A plan is a rectangle cut into the hallway, one or two rows of rooms on each side of it (each
row partitioned into rooms along the hallway) and optional end rooms closing the hallway's
ends, then turned and mirrored at random. :func:`adjacencies` lists the walls two rooms share
that can take a door. Used by :mod:`vlnkit.scenes.procedural.generator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from vlnkit.scenes.procedural.generator import GeneratorConfig

GRID = 0.05  # every plan coordinate is a multiple of this
DOOR_MARGIN = 0.25  # metres between a door opening and the end of the wall it is cut in
_PLAN_TRIES = 40
Rect = tuple[float, float, float, float]  # x0, y0, x1, y1


def floor_plan(
    rng: np.random.Generator, cfg: GeneratorConfig, *, stairs: bool = False
) -> tuple[list[Rect], int, int | None]:
    """Room rectangles of a storey (on the 5 cm grid), the hallway's index and the stairs room's.

    With ``stairs`` the plan must have a room along the hallway that can hold the stairs; the
    last try is a single row of rooms along the hallway, which always connects and always can.
    """
    n = int(rng.integers(cfg.num_rooms[0], cfg.num_rooms[1] + 1))
    for attempt in range(_PLAN_TRIES):
        rects = _try_plan(rng, cfg, n, simple=attempt == _PLAN_TRIES - 1)
        if rects is None or not _connected(range(len(rects)), adjacencies(rects, cfg.door_width)):
            continue
        rects = _transform(rng, rects)
        room = _pick_stairs(rng, rects, 0, cfg) if stairs else None
        if room is not None or not stairs:
            return rects, 0, room
    raise RuntimeError("floor_plan: the single-row fallback plan must always be connected")


def _try_plan(rng: np.random.Generator, cfg: GeneratorConfig, n: int, *, simple: bool) -> list[Rect] | None:
    """Hallway first, then rows of rooms along it and columns at its ends; None if infeasible."""
    lo, hi = cfg.room_size
    hw = float(rng.uniform(*cfg.hallway_width))
    rows = ["A1"] + (["B1"] if n >= 2 and not simple else [])
    rows += [r for r in ("A2", "B2") if f"{r[0]}1" in rows and n >= 4 and rng.random() < cfg.back_row_prob]
    depth = {r: float(rng.uniform(lo, hi)) for r in rows}
    total_depth = hw + sum(depth.values())
    caps = [] if simple else [rng.random() < cfg.end_room_prob for _ in range(2)]
    k_min, k_max = math.ceil(total_depth / hi), math.floor(total_depth / lo)
    cap_counts = [int(rng.integers(k_min, k_max + 1)) if c and k_min <= k_max else 0 for c in caps]
    cap_width = [float(rng.uniform(lo, hi)) if c else 0.0 for c in cap_counts]
    m = n - sum(cap_counts)
    if m < len(rows):
        return None
    counts = _split_count(rng, m, len(rows))
    if max(counts) * lo > min(counts) * hi:
        return None
    length = float(rng.uniform(max(counts) * lo, min(counts) * hi))
    return _assemble(rng, cfg, hw, length, rows, depth, counts, cap_counts, cap_width)


def _split_count(rng: np.random.Generator, m: int, parts: int) -> list[int]:
    """``m`` spread as evenly as possible over ``parts``, the remainder given to random parts."""
    counts = [m // parts] * parts
    for k in rng.permutation(parts)[: m % parts]:
        counts[int(k)] += 1
    return counts


def _assemble(
    rng: np.random.Generator, cfg: GeneratorConfig, hw: float, length: float, rows: list[str],
    depth: dict[str, float], counts: list[int], cap_counts: list[int], cap_width: list[float],
) -> list[Rect]:
    """Rectangles in the canonical frame: the hallway along x, side A below it, side B above."""
    lo, hi = cfg.room_size
    ys = {"A2": 0.0}
    ys["A1"] = depth.get("A2", 0.0)
    ys["H"] = ys["A1"] + depth["A1"]
    ys["B1"] = ys["H"] + hw
    ys["B2"] = ys["B1"] + depth.get("B1", 0.0)
    top = ys["B2"] + depth.get("B2", 0.0)
    x_start, x_end = cap_width[0] if cap_width else 0.0, (cap_width[0] if cap_width else 0.0) + length
    rects: list[Rect] = [(x_start, ys["H"], x_end, ys["H"] + hw)]
    for row, k in zip(rows, counts, strict=True):
        cuts = x_start + np.concatenate([[0.0], np.cumsum(_partition(rng, length, k, lo, hi))])
        rects += [(cuts[i], ys[row], cuts[i + 1], ys[row] + depth[row]) for i in range(k)]
    for side, (k, w) in enumerate(zip(cap_counts, cap_width, strict=True)):
        if k:
            cuts = np.concatenate([[0.0], np.cumsum(_partition(rng, top, k, lo, hi))])
            x0 = 0.0 if side == 0 else x_end
            rects += [(x0, cuts[i], x0 + w, cuts[i + 1]) for i in range(k)]
    return [tuple(snap(v) for v in r) for r in rects]  # type: ignore[misc]


def _partition(rng: np.random.Generator, total: float, k: int, lo: float, hi: float) -> np.ndarray:
    """``k`` lengths in ``[lo, hi]`` summing to ``total`` (which must lie in ``[k lo, k hi]``)."""
    w = rng.uniform(lo, hi, k)
    free = total - w.sum()
    room = (hi - w) if free > 0 else (w - lo)
    if room.sum() > 0:
        w = w + free * room / room.sum()  # spread by headroom: never leaves [lo, hi]
    return w


def snap(v: float) -> float:
    """A coordinate on the 5 cm grid."""
    return float(round(round(float(v) / GRID) * GRID, 3))


def _transform(rng: np.random.Generator, rects: list[Rect]) -> list[Rect]:
    """The plan turned a quarter (maybe) and mirrored (maybe), kept in the positive quadrant."""
    if rng.random() < 0.5:
        rects = [(y0, x0, y1, x1) for x0, y0, x1, y1 in rects]
    width, height = max(r[2] for r in rects), max(r[3] for r in rects)
    if rng.random() < 0.5:
        rects = [(snap(width - x1), y0, snap(width - x0), y1) for x0, y0, x1, y1 in rects]
    if rng.random() < 0.5:
        rects = [(x0, snap(height - y1), x1, snap(height - y0)) for x0, y0, x1, y1 in rects]
    return rects


@dataclass(frozen=True)
class Adjacency:
    """Two rooms sharing a stretch of wall long enough for a door."""

    a: int
    b: int
    axis: str  # "x": the shared wall runs along x at y = coord; "y": along y at x = coord
    coord: float
    lo: float  # the shared stretch along the wall
    hi: float


def adjacencies(rects: list[Rect], door_width: float) -> list[Adjacency]:
    """Pairs of rectangles whose shared boundary can take a door of ``door_width``."""
    need = door_width + 2 * DOOR_MARGIN
    found = []
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            adj = shared_wall(rects, a, b)
            if adj is not None and adj.hi - adj.lo >= need - 1e-9:
                found.append(adj)
    return found


def shared_wall(rects: list[Rect], a: int, b: int) -> Adjacency | None:
    """The boundary stretch two rectangles share, if any."""
    ax0, ay0, ax1, ay1 = rects[a]
    bx0, by0, bx1, by1 = rects[b]
    for c_a, c_b, axis in ((ay1, by0, "x"), (ay0, by1, "x"), (ax1, bx0, "y"), (ax0, bx1, "y")):
        if abs(c_a - c_b) < 1e-6:
            lo, hi = (max(ax0, bx0), min(ax1, bx1)) if axis == "x" else (max(ay0, by0), min(ay1, by1))
            if hi > lo:
                return Adjacency(a, b, axis, c_a, lo, hi)
    return None


def _connected(nodes: range | list[int], adjs: list[Adjacency]) -> bool:
    """Whether the adjacencies join all of ``nodes`` into one component."""
    nodes = list(nodes)
    parent = {n: n for n in nodes}

    def find(n: int) -> int:
        """The root of a node in the union-find forest."""
        while parent[n] != n:
            n = parent[n]
        return n

    for adj in adjs:
        if adj.a in parent and adj.b in parent:
            parent[find(adj.a)] = find(adj.b)
    return len({find(n) for n in nodes}) <= 1


def _pick_stairs(
    rng: np.random.Generator, plan: list[Rect], hallway: int, cfg: GeneratorConfig
) -> int | None:
    """A room along the hallway whose removal keeps the rest connected, to hold the stairs."""
    adjs = adjacencies(plan, cfg.door_width)
    along = [a.b if a.a == hallway else a.a for a in adjs if hallway in (a.a, a.b)]
    for k in rng.permutation(len(along)):
        cand = along[int(k)]
        rest = [i for i in range(len(plan)) if i != cand]
        if _connected(rest, [a for a in adjs if cand not in (a.a, a.b)]):
            return cand
    return None
