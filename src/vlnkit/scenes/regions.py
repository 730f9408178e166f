"""Region (room) labels per viewpoint, read from ``regions/{scan}.json`` files.

Matterport3D assigns every panorama to a labelled region (its ``.house`` files: kitchen,
hallway, ...); instructions lean on those rooms ("walk into the kitchen"). A region file
holds one scan's labels::

    {"<viewpoint id>": {"room": "laundry room", "doorway": false}, ...}

``room`` is a room type in plain words (the procedural world's ``ROOM_TYPES`` keys) and
``doorway`` says the viewpoint stands in a doorway between two rooms. ``vlnkit world build``
writes these files for procedural worlds; :func:`house_regions` makes one from a house.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, require, write_json
from vlnkit.scenes.procedural.house import House


@dataclass(frozen=True)
class Region:
    """The room a viewpoint is in."""

    room: str  # room type in plain words, e.g. "living room"
    doorway: bool  # the viewpoint stands in a doorway


def regions_path(directory: str | Path, scan: str) -> Path:
    """Path of one scan's region file inside a ``regions`` folder."""
    return Path(directory) / f"{scan}.json"


def parse_regions(data: Any, path: Path) -> dict[str, Region]:
    """Validate one region file's content (see the module docstring)."""
    if not isinstance(data, dict):
        raise DataFormatError(f"expected an object keyed by viewpoint, got {type(data).__name__}", path=path)
    return {vp: Region(require(rec, "room", str, path, vp), require(rec, "doorway", bool, path, vp))
            for vp, rec in data.items()}


class RegionAnnotations:
    """Lazily loaded region labels of the scans in a ``regions`` folder."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise DataFormatError("region folder not found", path=self.directory)
        self._scans: dict[str, dict[str, Region]] = {}

    def for_scan(self, scan: str) -> dict[str, Region]:
        """Viewpoint -> region of one scan (a missing file is a named error)."""
        if scan not in self._scans:
            path = regions_path(self.directory, scan)
            self._scans[scan] = parse_regions(read_json(path), path)
        return self._scans[scan]


def house_regions(house: House) -> dict[str, Region]:
    """Viewpoint -> region of a procedural house (a doorway viewpoint keeps the room it was filed under)."""
    kinds = {room.room_id: room.kind for room in house.rooms}
    return {vp.viewpoint_id: Region(kinds[vp.room_id], vp.at_door is not None) for vp in house.viewpoints}


def write_regions(directory: str | Path, house: House) -> Path:
    """Write a house's region file (atomically); its path."""
    path = regions_path(directory, house.scan)
    write_json(path, {vp: {"room": r.room, "doorway": r.doorway} for vp, r in house_regions(house).items()},
               indent=None)
    return path
