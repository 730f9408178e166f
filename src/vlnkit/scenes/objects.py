"""Object annotations per viewpoint, read from REVERIE ``BBox/{scan}_{viewpoint}.json`` files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, require, require_list_of

NUM_VIEWS = 36


@dataclass(frozen=True)
class ViewpointObject:
    """One annotated object as seen from one viewpoint."""

    object_id: str
    name: str
    view_indices: tuple[int, ...]  # the 0-35 discretized views in which it is visible
    boxes: tuple[tuple[float, float, float, float], ...]  # (x, y, w, h) per view index, pixels


def bbox_path(directory: str | Path, scan: str, viewpoint: str) -> Path:
    """Path of one viewpoint's annotation file inside a REVERIE ``BBox`` folder."""
    return Path(directory) / f"{scan}_{viewpoint}.json"


def parse_bbox_file(data: Any, path: Path, viewpoint: str) -> tuple[ViewpointObject, ...]:
    """Validate one BBox file's content: ``{viewpoint: {objId: {name, visible_pos, bbox2d}}}``."""
    if not isinstance(data, dict) or viewpoint not in data:
        raise DataFormatError(f"expected an object keyed by viewpoint {viewpoint!r}", path=path)
    entries = data[viewpoint]
    if not isinstance(entries, dict):
        raise DataFormatError("expected an object of objects", path=path, record=viewpoint)
    objects = []
    for obj_id, record in entries.items():
        name = require(record, "name", str, path, obj_id)
        views = require_list_of(record, "visible_pos", int, path, obj_id, nonempty=False)
        boxes = require_list_of(record, "bbox2d", list, path, obj_id, nonempty=False)
        if len(boxes) != len(views):
            raise DataFormatError(
                f"{len(boxes)} boxes for {len(views)} views", path=path, record=obj_id, field="bbox2d"
            )
        if any(not 0 <= v < NUM_VIEWS for v in views):
            raise DataFormatError(
                "view indices must lie in 0..35", path=path, record=obj_id, field="visible_pos"
            )
        if any(len(b) != 4 for b in boxes):
            raise DataFormatError("each box is [x, y, w, h]", path=path, record=obj_id, field="bbox2d")
        objects.append(
            ViewpointObject(
                object_id=str(obj_id),
                name=name,
                view_indices=tuple(views),
                boxes=tuple(tuple(float(x) for x in b) for b in boxes),  # type: ignore[misc]
            )
        )
    return tuple(objects)


class ObjectAnnotations:
    """Lazily read, memoized object annotations of a REVERIE ``BBox`` folder.

    A viewpoint without a file has no annotated objects (REVERIE omits such files).
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise DataFormatError("object annotation folder does not exist", path=self.directory)
        self._memo: dict[tuple[str, str], tuple[ViewpointObject, ...]] = {}

    def objects(self, scan: str, viewpoint: str) -> tuple[ViewpointObject, ...]:
        """The objects annotated at one viewpoint (empty when it has no file)."""
        key = (scan, viewpoint)
        found = self._memo.get(key)
        if found is None:
            path = bbox_path(self.directory, scan, viewpoint)
            found = parse_bbox_file(read_json(path), path, viewpoint) if path.exists() else ()
            self._memo[key] = found
        return found
