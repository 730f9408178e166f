"""The data the page reads: the episode table (``data/index.js``) and one scan's episodes and map.

Viewpoints are sent once per scan, in the nav-graph's order, and referred to by index. The map
of a scan is drawn in picture pixels (``px``): on a procedural world they match the floor plan
picture of each storey (``img/plan/{scan}_{storey}.png``); on a real nav-graph they fit the
viewpoints' x, y into a fixed box, and floors are told apart by gaps in height (``level``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vlnkit.datasets.episode import Episode
from vlnkit.evaluation.scorer import SUMMARY_KEYS
from vlnkit.scenes.graph import NavGraph
from vlnkit.scenes.procedural.coords import storey_of
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, House
from vlnkit.viewer.runs import ViewData

TABLE_METRICS = ("sr", "osr", "spl", "ne", "oe", "tl", "ndtw", "sdtw", "cls", "steps")
PLAN_SCALE = 40.0  # pixels per metre of a procedural floor plan (worlds.pictures' default)
FIT = (900.0, 640.0)  # pixels: the box a real scan's nav-graph is fitted into
FIT_PAD = 24.0
LEVEL_SPAN = 2.2  # metres: a floor holds the viewpoints up to this far above its lowest one
HEADINGS = 12  # directions of the object lists (30 degrees each, as the 36 discretized views)


def index_payload(data: ViewData) -> dict[str, Any]:
    """The table: episodes, each run's per-episode metrics (rounded), and each run's exact summary."""
    eps = data.episodes
    first = data.runs[0]
    return {
        "episodes_path": str(data.episodes_path),
        "world": "procedural" if data.world is not None else "navgraph",
        "metrics": list(TABLE_METRICS),
        "summary_keys": list(SUMMARY_KEYS),
        "runs": [{"name": r.name, "path": str(r.path), "summary": r.summary,
                  "has_steps": bool(r.steps)} for r in data.runs],
        "episodes": {
            "id": [e.instr_id for e in eps],
            "scan": [e.scan for e in eps],
            "shortest": [round(first.scores[e.instr_id].shortest, 2) for e in eps],
        },
        "scores": [{m: [round(float(getattr(r.scores[e.instr_id], m)), 4) for e in eps]
                    for m in TABLE_METRICS} for r in data.runs],
    }


def floor_levels(z: np.ndarray) -> np.ndarray:
    """(N,) the floor of each camera height: from the lowest up, a floor spans LEVEL_SPAN metres.

    Real scans carry no floor labels in their connectivity files; floors are about 3 m apart and
    stairs put viewpoints between them, so a gap rule fails where a span rule does not.
    """
    level = np.zeros(len(z), dtype=np.int64)
    order = np.argsort(z, kind="stable")
    floor, base = 0, float(z[order[0]]) if len(z) else 0.0
    for i in order:
        if z[i] > base + LEVEL_SPAN:
            floor, base = floor + 1, float(z[i])
        level[i] = floor
    return level


def _fit_layout(graph: NavGraph) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """(N, 2) pixels and (N,) floor of a real scan's viewpoints; the floors' descriptions."""
    pos = graph.positions  # (N, 3)
    inc = graph.included if graph.included.any() else np.ones(len(pos), bool)
    lo, hi = pos[inc, :2].min(axis=0), pos[inc, :2].max(axis=0)  # (2,), (2,)
    span = np.maximum(hi - lo, 1e-6)
    scale = float(min((FIT[0] - 2 * FIT_PAD) / span[0], (FIT[1] - 2 * FIT_PAD) / span[1]))
    px = np.stack([FIT_PAD + (pos[:, 0] - lo[0]) * scale,
                   FIT_PAD + (hi[1] - pos[:, 1]) * scale], axis=1)  # (N, 2) +y up on the page
    level = np.zeros(len(pos), dtype=np.int64)
    level[inc] = floor_levels(pos[inc, 2])  # excluded viewpoints are not drawn
    width, height = span * scale + 2 * FIT_PAD
    levels = [{"label": f"floor {k} (z ~ {float(np.median(pos[level == k, 2])):.1f} m)", "image": None,
               "width": round(float(width)), "height": round(float(height))}
              for k in range(int(level.max()) + 1)]
    return px, level, levels


def plan_box(house: House) -> tuple[int, int]:
    """(width, height) in pixels of a house's cropped floor plan (see :func:`vlnkit.viewer.pictures`)."""
    from vlnkit.worlds.pictures import _PAD

    x0, y0, x1, y1 = house.extent
    return int((x1 - x0) * PLAN_SCALE) + 2 * _PAD, int((y1 - y0) * PLAN_SCALE) + 2 * _PAD


def _house_layout(graph: NavGraph, house: House) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """Pixels on the house's floor plan pictures and storeys of a procedural scan's viewpoints."""
    from vlnkit.worlds.pictures import _PAD

    x0, y0, _, _ = house.extent
    width, height = plan_box(house)
    plan_h = height - 2 * _PAD
    pos = graph.positions
    px = np.stack([_PAD + (pos[:, 0] - x0) * PLAN_SCALE,
                   _PAD + plan_h - (pos[:, 1] - y0) * PLAN_SCALE], axis=1)  # (N, 2) as plan_picture's px
    level = np.array([storey_of(float(z), CAMERA_HEIGHT) for z in pos[:, 2]], dtype=np.int64)
    levels = [{"label": f"storey {s}", "image": f"img/plan/{graph.scan}_{s}.png", "width": width,
               "height": height} for s in range(house.storeys)]
    return px, np.minimum(level, house.storeys - 1), levels


def _nearest_reference(graph: NavGraph, walked: list[int], reference: list[int]) -> list[int]:
    """For each trajectory entry, the reference path index nearest to it (the later one on a tie)."""
    d = graph.distances[np.asarray(walked)[:, None], np.asarray(reference)[None, :]]  # (K, R)
    return [len(reference) - 1 - int(j) for j in np.argmin(d[:, ::-1], axis=1)]


def _episode(data: ViewData, graph: NavGraph, episode: Episode) -> dict[str, Any]:
    """One episode's instruction, reference and every run's trajectory with its step records."""
    reference = [graph.index[v] for v in episode.path]
    runs: list[dict[str, Any] | None] = []
    for run in data.runs:
        trajectory = run.trajectories.get(episode.instr_id)
        if trajectory is None:
            runs.append(None)
            continue
        walked = [graph.index[v] for v, _, _ in trajectory]
        runs.append({"traj": [[i, round(h, 4), round(e, 4)] for i, (_, h, e) in zip(walked, trajectory,
                                                                                   strict=True)],
                     "near": _nearest_reference(graph, walked, reference),
                     "steps": list(run.steps[episode.instr_id]) if episode.instr_id in run.steps else None})
    return {"instruction": episode.instruction, "sub": list(episode.sub_instructions),
            "chunks": [list(c) for c in episode.chunk_view], "heading": episode.heading,
            "path": reference, "object_id": episode.object_id, "runs": runs}


def _objects(data: ViewData, graph: NavGraph, visited: set[int]) -> dict[str, list[list[str]]]:
    """Names of the objects seen in each of 12 directions from every visited viewpoint."""
    if data.objects is None:
        return {}
    out = {}
    for i in sorted(visited):
        vp = graph.viewpoints[i]
        names: list[list[str]] = [[] for _ in range(HEADINGS)]
        for obj in data.objects.objects(graph.scan, vp):
            for k in sorted({v % HEADINGS for v in obj.view_indices}):
                if obj.name not in names[k]:
                    names[k].append(obj.name)
        out[vp] = names
    return out


def scan_payload(data: ViewData, scan: str, house: House | None) -> dict[str, Any]:
    """One scan: its map (pixels, floors, edges) and every shown episode in it."""
    graph = data.scenes[scan]
    px, level, levels = _fit_layout(graph) if house is None else _house_layout(graph, house)
    inc = graph.included
    edges = [[i, int(j)] for i in range(graph.num_viewpoints)
             for j in graph.indices[graph.indptr[i]:graph.indptr[i + 1]] if i < j]
    episodes = {e.instr_id: _episode(data, graph, e) for e in data.episodes if e.scan == scan}
    visited = {s[0] for ep in episodes.values() for r in ep["runs"] if r for s in r["traj"]}
    visited |= {i for ep in episodes.values() for i in ep["path"]}
    return {
        "scan": scan,
        "viewpoints": list(graph.viewpoints),
        "px": [[round(float(u), 1), round(float(v), 1)] if inc[i] else None for i, (u, v) in enumerate(px)],
        "level": level.tolist(),
        "levels": levels,
        "edges": edges,
        "episodes": episodes,
        "objects": _objects(data, graph, visited),
        "panoramas": house is not None and data.config.panoramas,
    }


def visited_viewpoints(payload: dict[str, Any]) -> list[str]:
    """Viewpoint ids on any trajectory or reference path of a scan payload (what an export renders)."""
    ids = payload["viewpoints"]
    seen = {s[0] for ep in payload["episodes"].values() for r in ep["runs"] if r for s in r["traj"]}
    seen |= {i for ep in payload["episodes"].values() for i in ep["path"]}
    return [ids[i] for i in sorted(seen)]
