"""The geometry of a procedural house: rooms, solid pieces, doors, objects, viewpoints.

Everything is axis-aligned and made of three primitive shapes (box, vertical cylinder, sphere),
so one vectorized ray caster renders it and one rasterizer builds its occupancy map. Walls are
stored as the solid boxes left after cutting door openings (a lintel box spans each door's top).

Coordinates follow Matterport: metres, z up, heading clockwise from +y. Storey ``k`` has its
floor at ``z = k * STOREY_HEIGHT``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STOREY_HEIGHT = 3.0  # metres from one floor to the next
CEILING_HEIGHT = 2.7  # metres above a storey's floor
DOOR_HEIGHT = 2.1
CAMERA_HEIGHT = 1.5  # above the floor, as the Matterport tripod and VLN-CE's agent

Color = tuple[float, float, float]  # linear RGB in [0, 1]

# Room types the generator knows, each with the Matterport region label it corresponds to.
ROOM_TYPES = {
    "hallway": "hallway",
    "bedroom": "bedroom",
    "bathroom": "bathroom",
    "kitchen": "kitchen",
    "living room": "living room",
    "dining room": "dining room",
    "office": "office",
    "gym": "gym",
    "closet": "closet",
    "laundry room": "laundryroom",
    "entryway": "entryway/foyer/lobby",
    "stairs": "stairs",
}

TEXTURES = ("plain", "wood", "tile", "carpet", "stripes", "checker", "marble", "fabric")
SHAPES = ("box", "cylinder", "sphere")


@dataclass(frozen=True)
class Room:
    """An axis-aligned rectangular room on one storey."""

    room_id: int
    kind: str  # a key of ROOM_TYPES
    storey: int
    x0: float
    y0: float
    x1: float
    y1: float
    floor_color: Color
    floor_texture: str
    wall_color: Color
    wall_texture: str

    @property
    def center(self) -> tuple[float, float]:
        """Centre of the floor rectangle."""
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def contains(self, x: float, y: float) -> bool:
        """Whether a floor point lies inside the rectangle (edges included)."""
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Solid:
    """A piece of solid geometry that is not an object: a wall piece, a lintel, a stair step."""

    x0: float
    y0: float
    z0: float
    x1: float
    y1: float
    z1: float
    color: Color
    texture: str
    kind: str = "wall"  # "wall", "lintel", "stairs"


@dataclass(frozen=True)
class Door:
    """An opening between two rooms (or a room and a hallway) in a wall."""

    door_id: int
    x: float  # centre of the opening on the floor
    y: float
    storey: int
    axis: str  # "x": the wall runs along x (the opening spans x); "y": along y
    width: float
    rooms: tuple[int, int]
    style: str = "plain"  # "plain", or a distinctive look usable as a trigger, e.g. "red arched"


@dataclass(frozen=True)
class HouseObject:
    """A piece of furniture or an everyday object (mpcat40 category)."""

    object_id: int
    category: str  # mpcat40 name: "bed", "chair", "sofa", "sink", "picture", ...
    name: str  # the words an instruction uses: "blue sofa", "yoga ball"
    shape: str  # "box", "cylinder" or "sphere"
    center: tuple[float, float, float]  # x, y of the footprint centre; z of the *bottom*
    size: tuple[float, float, float]  # box: extents (sx, sy, sz); cylinder/sphere: (2r, 2r, height)
    color: Color
    texture: str
    room_id: int
    trigger: str | None = None  # "yoga ball", "wall painting", ... when planted as a trigger
    on_floor: bool = True  # stands on the floor and blocks walking (a wall picture does not)

    @property
    def bounds(self) -> tuple[float, float, float, float, float, float]:
        """Axis-aligned bounding box (x0, y0, z0, x1, y1, z1)."""
        cx, cy, z = self.center
        sx, sy, sz = self.size
        return (cx - sx / 2, cy - sy / 2, z, cx + sx / 2, cy + sy / 2, z + sz)


@dataclass(frozen=True)
class Viewpoint:
    """A nav-graph node: a camera position (floor point + CAMERA_HEIGHT) in a room."""

    viewpoint_id: str
    x: float
    y: float
    z: float  # camera height in world coordinates (floor z + CAMERA_HEIGHT)
    room_id: int
    at_door: int | None = None  # door id when the viewpoint stands in a doorway


@dataclass(frozen=True)
class House:
    """One procedural building: its scan id, geometry, objects and nav-graph nodes."""

    scan: str
    seed: int
    storeys: int
    rooms: tuple[Room, ...]
    solids: tuple[Solid, ...]
    doors: tuple[Door, ...]
    objects: tuple[HouseObject, ...]
    viewpoints: tuple[Viewpoint, ...] = ()
    edges: tuple[tuple[int, int], ...] = ()  # viewpoint index pairs, i < j
    extent: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # x0, y0, x1, y1 of the plan
    meta: dict[str, object] = field(default_factory=dict, compare=False)

    def room_at(self, x: float, y: float, storey: int = 0) -> Room | None:
        """The room containing a floor point on a storey, if any."""
        for room in self.rooms:
            if room.storey == storey and room.contains(x, y):
                return room
        return None

    def viewpoint_positions(self) -> np.ndarray:
        """(N, 3) camera positions of the viewpoints, in index order."""
        return np.array([(v.x, v.y, v.z) for v in self.viewpoints], dtype=np.float64).reshape(-1, 3)
