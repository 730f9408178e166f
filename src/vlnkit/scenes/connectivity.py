"""Read Matterport3D connectivity files (``{scan}_connectivity.json``, ``scans.txt``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vlnkit.errors import DataFormatError, UnknownScanError
from vlnkit.io import read_json, require, require_list_of
from vlnkit.scenes.graph import NavGraph, compile_graph


def connectivity_path(directory: str | Path, scan: str) -> Path:
    """Path of one scan's connectivity file inside a connectivity folder."""
    return Path(directory) / f"{scan}_connectivity.json"


def list_scans(directory: str | Path) -> list[str]:
    """Scan ids of a connectivity folder: from ``scans.txt`` when present, else the files."""
    directory = Path(directory)
    if not directory.is_dir():
        raise DataFormatError("connectivity folder does not exist", path=directory)
    listing = directory / "scans.txt"
    if listing.exists():
        return [s.strip() for s in listing.read_text().splitlines() if s.strip()]
    return sorted(p.name[: -len("_connectivity.json")] for p in directory.glob("*_connectivity.json"))


def parse_connectivity(scan: str, data: Any, path: Path) -> NavGraph:
    """Validate the parsed content of one connectivity file and compile its graph."""
    if not isinstance(data, list) or not data:
        raise DataFormatError("expected a non-empty list of viewpoint records", path=path)
    n = len(data)
    viewpoints: list[str] = []
    positions = np.zeros((n, 3))
    heights = np.zeros(n)
    included = np.zeros(n, dtype=bool)
    unobstructed = np.zeros((n, n), dtype=bool)
    for i, record in enumerate(data):
        viewpoints.append(require(record, "image_id", str, path, i))
        pose = require_list_of(record, "pose", float, path, i)
        if len(pose) != 16:
            raise DataFormatError("expected 16 numbers (a 4x4 matrix)", path=path, record=i, field="pose")
        positions[i] = (pose[3], pose[7], pose[11])
        heights[i] = float(record.get("height", 0.0))
        included[i] = require(record, "included", bool, path, i)
        row = require_list_of(record, "unobstructed", bool, path, i)
        if len(row) != n:
            raise DataFormatError(
                f"expected {n} flags (one per viewpoint), got {len(row)}",
                path=path, record=i, field="unobstructed",
            )
        unobstructed[i] = row
    if len(set(viewpoints)) != n:
        dup = next(v for v in viewpoints if viewpoints.count(v) > 1)
        raise DataFormatError(f"viewpoint {dup!r} appears twice", path=path, field="image_id")
    return compile_graph(scan, tuple(viewpoints), positions, heights, included, unobstructed)


def load_connectivity_file(directory: str | Path, scan: str) -> NavGraph:
    """Parse and compile one scan from its connectivity file (no cache)."""
    path = connectivity_path(directory, scan)
    if not path.exists():
        raise UnknownScanError(
            f"{path}: scan {scan!r} has no connectivity file in {directory}", path=None
        )
    return parse_connectivity(scan, read_json(path), path)
