"""Observation builder: up to N objects around each viewpoint (feature, orientation, box size, category).

Where :class:`~vlnkit.envs.object_obs.ObjectObservation` lists the objects of each of the 36
views, this builder lists the objects of the whole panorama once each (the thesis's OLC and
object-transformer input, Ossandón 2023 sec. 4.5): an object seen in several views takes the
view where its box is largest. Its orientation is that of its box centre, through MatterSim's
640 x 480, 60 degree (vertical) camera of that view, relative to the agent's heading (positive
to the right, wrapped into [-pi, pi)) and elevation (positive up).

Handled as documented (each covered by a test):

* a viewpoint with zero objects: ``object_count`` 0, every slot padding (features zero);
* more objects than the cap ``max_objects``: the largest boxes are kept, the rest dropped;
* a name outside the mpcat40 words and their synonyms: category ``misc`` (40), as
  :func:`vlnkit.scenes.procedural.semantics.category_index` does;
* a box partly outside the 640 x 480 image: clipped to it; a box with nothing left inside the
  image in every view it is listed in: the object is dropped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from vlnkit.envs.core import ArraySpec, EnvState, ObsSpec, TargetLayout
from vlnkit.envs.geometry import VIEW_ELEVATIONS, VIEW_HEADINGS, wrap_angle
from vlnkit.envs.tables import CompiledTables
from vlnkit.errors import ConfigError
from vlnkit.scenes.objects import ObjectAnnotations, ViewpointObject
from vlnkit.scenes.procedural.house import ROOM_TYPES
from vlnkit.scenes.procedural.semantics import MISC, MPCAT40
from vlnkit.scenes.regions import MATTERPORT_REGION_WORDS, RegionAnnotations

IMAGE_W, IMAGE_H = 640.0, 480.0  # MatterSim's default camera, the frame of REVERIE's boxes
FOCAL = (IMAGE_H / 2) / math.tan(math.radians(30.0))  # pixels, VFOV 60 degrees
DEFAULT_MAX_OBJECTS = 32  # the thesis samples at most 32 objects per viewpoint
NUM_CATEGORIES = len(MPCAT40)  # 42 ids: 0 void (padding) .. 41 unlabeled
# room types of the room classification task: Matterport's region words and the procedural world's
ROOM_CLASSES: tuple[str, ...] = tuple(sorted(set(MATTERPORT_REGION_WORDS.values()) | set(ROOM_TYPES)))

# REVERIE / Matterport raw words -> the mpcat40 name they belong to (words already equal to an
# mpcat40 name map to themselves).
SYNONYMS: dict[str, str] = {
    "pillow": "cushion", "light": "lighting", "lamp": "lighting", "chandelier": "lighting",
    "shelf": "shelving", "shelves": "shelving", "bookshelf": "shelving", "bookcase": "shelving",
    "stair": "stairs", "step": "stairs", "staircase": "stairs", "steps": "stairs",
    "armchair": "chair", "couch": "sofa", "tv": "tv_monitor", "monitor": "tv_monitor",
    "television": "tv_monitor", "screen": "tv_monitor", "desk": "table", "pillar": "column",
    "countertop": "counter", "nightstand": "chest_of_drawers", "dresser": "chest_of_drawers",
    "drawers": "chest_of_drawers", "drawer": "chest_of_drawers", "painting": "picture",
    "photo": "picture", "poster": "picture", "frame": "picture", "washbasin": "sink",
    "refrigerator": "appliances", "fridge": "appliances", "oven": "appliances",
    "microwave": "appliances", "stove": "appliances", "washer": "appliances", "dryer": "appliances",
    "bench": "seating", "ottoman": "seating", "decoration": "objects", "vase": "objects",
    "box": "objects", "pot": "objects", "book": "objects", "bottle": "objects", "basket": "objects",
    "container": "objects", "plate": "objects", "statue": "objects", "toiletry": "objects",
    "shoes": "clothes", "shoe": "clothes", "coat": "clothes", "doorway": "door", "doorframe": "door",
    "tub": "bathtub", "bath": "bathtub", "blind": "blinds", "rail": "railing", "banister": "railing",
    "handrail": "railing", "plant": "plant", "flower": "plant", "flowers": "plant", "tree": "plant",
    "wardrobe": "cabinet", "cupboard": "cabinet", "closet": "cabinet", "rug": "floor",
    "carpet": "floor", "mat": "floor", "stool": "stool", "bed": "bed", "headboard": "bed",
    "board": "board_panel", "panel": "board_panel", "whiteboard": "board_panel",
}
_INDEX = {name: i for i, name in enumerate(MPCAT40)}


def mpcat40_of(name: str) -> int:
    """mpcat40 id of a raw object name: the whole name, else its words from the last; unknown -> misc (40)."""
    key = name.strip().lower().replace(" ", "_").replace("#", "_")
    if key in _INDEX:
        return _INDEX[key]
    for word in reversed([w for w in key.split("_") if w]):
        word = SYNONYMS.get(word, word)
        if word in _INDEX:
            return _INDEX[word]
    return MISC


def clip_box(box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """``(x, y, w, h)`` clipped to the 640 x 480 image (w or h 0 when nothing is inside)."""
    x, y, w, h = box
    x0, y0 = min(max(x, 0.0), IMAGE_W), min(max(y, 0.0), IMAGE_H)
    x1, y1 = min(max(x + w, 0.0), IMAGE_W), min(max(y + h, 0.0), IMAGE_H)
    return x0, y0, x1 - x0, y1 - y0


def box_orientation(view: int, box: tuple[float, float, float, float]) -> tuple[float, float]:
    """(heading in [0, 2pi), elevation) of a box centre seen in view ``view`` (0..35), radians."""
    x, y, w, h = box
    dx, dy = x + w / 2 - IMAGE_W / 2, y + h / 2 - IMAGE_H / 2  # pixels right of / below the centre
    heading = float(VIEW_HEADINGS[view]) + math.atan2(dx, FOCAL)
    elevation = float(VIEW_ELEVATIONS[view]) - math.atan2(dy, math.hypot(FOCAL, dx))
    return heading % (2 * math.pi), elevation


class _InstanceTables:
    """Per global viewpoint, its objects (largest box first), padded to N."""

    def __init__(self, v: int, n: int) -> None:
        self.names = np.zeros((v, n), dtype=np.int64)  # (V, N) name id, 0 pad
        self.category = np.zeros((v, n), dtype=np.int64)  # (V, N) mpcat40 id, 0 pad
        self.heading = np.zeros((v, n), dtype=np.float32)  # (V, N) absolute box-centre heading
        self.elevation = np.zeros((v, n), dtype=np.float32)  # (V, N)
        self.size = np.zeros((v, n, 2), dtype=np.float32)  # (V, N, 2) box w, h / image w, h
        self.counts = np.zeros(v, dtype=np.int64)  # (V,)


def _instance(obj: ViewpointObject) -> tuple[float, int, tuple[float, float, float, float]] | None:
    """(clipped area, view, clipped box) of the view showing ``obj``'s largest box; None if none is inside."""
    best = None
    for view, box in zip(obj.view_indices, obj.boxes, strict=True):
        clipped = clip_box(box)
        area = clipped[2] * clipped[3]
        if area > 0 and (best is None or area > best[0]):
            best = (area, view, clipped)
    return best


class PanoramaObjectObservation:
    """Up to ``max_objects`` objects around each agent's viewpoint (see the module docstring).

    Adds, with N = ``max_objects``: ``object_names`` (B, N) int64 ids into ``vocabulary``
    (0 pad), ``object_features`` (B, N, F) float32 name embeddings (``name_vectors`` of the
    vocabulary; zeros on padding; F = 0 without ``name_vectors``), ``object_category`` (B, N)
    int64 mpcat40 ids (0 pad), ``object_heading`` / ``object_elevation`` (B, N) float32 radians
    relative to the agent, ``object_size`` (B, N, 2) float32 box width and height as fractions
    of the image, ``object_count`` (B,) int64 (slots ``< count`` are real).
    """

    def __init__(
        self,
        annotations: ObjectAnnotations,
        *,
        max_objects: int = DEFAULT_MAX_OBJECTS,
        name_vectors: Callable[[Sequence[str]], np.ndarray] | None = None,
        vocabulary: Sequence[str] | None = None,
    ) -> None:
        if isinstance(max_objects, bool) or not isinstance(max_objects, int) or max_objects < 1:
            raise ConfigError(f"PanoramaObjectObservation.max_objects: expected a positive integer, "
                              f"got {max_objects!r}")
        self.annotations = annotations
        self.max_objects = max_objects
        self.name_vectors = name_vectors
        self._given = None if vocabulary is None else ("<pad>", "<unk>", *vocabulary)
        self.vocabulary: tuple[str, ...] = self._given or ()
        self._vectors: np.ndarray | None = None
        self._tables: tuple[CompiledTables, _InstanceTables] | None = None

    def _compile(self, tables: CompiledTables) -> _InstanceTables:
        """Read every compiled viewpoint's objects into padded arrays."""
        per_vp = [self.annotations.objects(tables.scans[s], vp)
                  for s, vp in zip(tables.vp_scan.tolist(), tables.viewpoint_ids, strict=True)]
        if self._given is None:
            self.vocabulary = ("<pad>", "<unk>", *sorted({o.name for objs in per_vp for o in objs}))
        ids = {name: i for i, name in enumerate(self.vocabulary)}
        out = _InstanceTables(len(per_vp), self.max_objects)
        for v, objs in enumerate(per_vp):
            found = [(inst, o.name) for o in objs if (inst := _instance(o)) is not None]
            found.sort(key=lambda f: -f[0][0])  # largest box first, then the cap
            for j, ((_, view, box), name) in enumerate(found[: self.max_objects]):
                out.names[v, j], out.category[v, j] = ids.get(name, 1), mpcat40_of(name)
                out.heading[v, j], out.elevation[v, j] = box_orientation(view, box)
                out.size[v, j] = (box[2] / IMAGE_W, box[3] / IMAGE_H)
            out.counts[v] = min(len(found), self.max_objects)
        self._vectors = (np.zeros((len(self.vocabulary), 0), np.float32) if self.name_vectors is None
                         else np.asarray(self.name_vectors(self.vocabulary), dtype=np.float32))
        self._vectors[:1] = 0.0  # padding
        return out

    def tables_for(self, tables: CompiledTables) -> _InstanceTables:
        """The object arrays of a compiled scan set (built on first use)."""
        if self._tables is None or self._tables[0] is not tables:
            self._tables = (tables, self._compile(tables))
        return self._tables[1]

    def features_of(self, names: np.ndarray) -> np.ndarray:
        """(..., F) float32 name embeddings of name ids (..., ) (after a first ``build``)."""
        if self._vectors is None:
            raise ConfigError("PanoramaObjectObservation.features_of: no tables yet (call build first)")
        return self._vectors[names]

    @property
    def feature_dim(self) -> int | None:
        """F, once the tables are built (None before)."""
        return None if self._vectors is None else int(self._vectors.shape[1])

    def spec(self, targets: TargetLayout | None) -> ObsSpec:
        """The object keys (see the class docstring); F is the data's."""
        if targets is None:
            raise ConfigError("PanoramaObjectObservation needs a nav-graph (discrete) env; "
                              "this env is continuous")
        n = self.max_objects
        return {"object_names": ArraySpec("int64", (n,)),
                "object_features": ArraySpec("float32", (n, None)),
                "object_category": ArraySpec("int64", (n,)), "object_heading": ArraySpec("float32", (n,)),
                "object_elevation": ArraySpec("float32", (n,)), "object_size": ArraySpec("float32", (n, 2)),
                "object_count": ArraySpec("int64", ())}

    def build(self, state: EnvState) -> dict[str, np.ndarray]:
        """The object arrays of the batch in ``state`` (orientations relative to each agent)."""
        g = state.require_graph("PanoramaObjectObservation")
        obj = self.tables_for(g.tables)
        vp = g.viewpoint  # (B,)
        real = np.arange(self.max_objects) < obj.counts[vp][:, None]  # (B, N)
        heading = wrap_angle(obj.heading[vp] - state.heading[:, None]) * real  # (B, N)
        elevation = (obj.elevation[vp] - state.elevation[:, None]) * real  # (B, N)
        names = obj.names[vp]  # (B, N)
        return {"object_names": names, "object_features": self.features_of(names),  # (B, N, F)
                "object_category": obj.category[vp], "object_heading": heading.astype(np.float32),
                "object_elevation": elevation.astype(np.float32), "object_size": obj.size[vp],  # (B, N, 2)
                "object_count": obj.counts[vp]}  # (B,)


class RoomLabelObservation:
    """Observation builder: ``room_label`` (B,) int64, the agent's room type as an index into
    :data:`ROOM_CLASSES`, -1 where the viewpoint has no label or its room is not a known type."""

    def __init__(self, regions: RegionAnnotations) -> None:
        self.regions = regions
        self._index = {room: i for i, room in enumerate(ROOM_CLASSES)}
        self._tables: tuple[CompiledTables, np.ndarray] | None = None

    def table_for(self, tables: CompiledTables) -> np.ndarray:
        """(V,) room index of every compiled viewpoint."""
        if self._tables is None or self._tables[0] is not tables:
            labels = np.full(len(tables.viewpoint_ids), -1, dtype=np.int64)  # (V,)
            for v, (vp, s) in enumerate(zip(tables.viewpoint_ids, tables.vp_scan.tolist(), strict=True)):
                region = self.regions.for_scan(tables.scans[s]).get(vp)
                if region is not None:
                    labels[v] = self._index.get(region.room, -1)
            self._tables = (tables, labels)
        return self._tables[1]

    def spec(self, targets: TargetLayout | None) -> ObsSpec:
        """``room_label`` (B,) int64."""
        if targets is None:
            raise ConfigError("RoomLabelObservation needs a nav-graph (discrete) env; this env is continuous")
        return {"room_label": ArraySpec("int64", ())}

    def build(self, state: EnvState) -> dict[str, np.ndarray]:
        """The room labels of the batch's viewpoints."""
        g = state.require_graph("RoomLabelObservation")
        return {"room_label": self.table_for(g.tables)[g.viewpoint]}  # (B,)
