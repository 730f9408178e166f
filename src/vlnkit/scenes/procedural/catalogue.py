"""The object catalogue (mpcat40 categories), what each room type holds, and object placement.

Each :class:`ObjectSpec` is one kind of thing a category covers ("appliances" holds a fridge,
an oven and a washing machine). Sizes are ``(along the wall, depth, height)`` ranges in metres;
cylinders and spheres use the first number as their diameter. ``placement`` says where an
instance goes: ``wall`` (on the floor, back to a wall), ``corner``, ``free`` (away from the
walls), ``near`` / ``on`` a support category (chairs at a table, a lamp on it), or ``hung`` on a
wall at ``elevation`` metres above the floor. Instances are named from their colour and noun
("blue sofa", "wooden table"). Special trigger objects ("yoga ball", "wall painting") and
distinctive door styles serve the backdoor-attack work; :func:`plant_trigger` places one in an
existing house.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from vlnkit.errors import ConfigError, UnknownNameError
from vlnkit.scenes.procedural.house import (
    STOREY_HEIGHT,
    Color,
    Door,
    House,
    HouseObject,
    Room,
)
from vlnkit.scenes.procedural.navgraph import graph_connected, graph_points
from vlnkit.scenes.procedural.occupancy import room_stays_walkable

COLORS: dict[str, Color] = {
    "white": (0.92, 0.92, 0.9), "black": (0.07, 0.07, 0.08), "grey": (0.5, 0.5, 0.52),
    "silver": (0.75, 0.76, 0.8), "red": (0.75, 0.1, 0.1), "blue": (0.15, 0.3, 0.75),
    "navy": (0.1, 0.12, 0.35), "green": (0.2, 0.55, 0.25), "teal": (0.1, 0.5, 0.5),
    "yellow": (0.92, 0.8, 0.2), "orange": (0.95, 0.5, 0.1), "pink": (0.95, 0.5, 0.7),
    "purple": (0.5, 0.2, 0.6), "brown": (0.42, 0.26, 0.14), "beige": (0.85, 0.78, 0.62),
    "cream": (0.95, 0.92, 0.8), "wooden": (0.6, 0.4, 0.22), "gold": (0.85, 0.65, 0.2),
}
BRIGHT = ("pink", "purple", "orange", "yellow", "teal", "red")
DOOR_STYLES = ("red arched", "striped", "green panelled", "yellow round-top")
PLACEMENTS = ("wall", "corner", "free", "near", "on", "hung")
DOOR_CLEARANCE = 0.8  # metres kept free in front of a door, on both sides
GAP = 0.05  # metres between neighbouring objects
_TRIES = 24


@dataclass(frozen=True)
class ObjectSpec:
    """One kind of object: mpcat40 category, noun, shape, size ranges, look and placement."""

    category: str
    noun: str
    shape: str
    size_lo: tuple[float, float, float]
    size_hi: tuple[float, float, float]
    placement: str
    colors: tuple[str, ...]
    textures: tuple[str, ...]
    elevation: tuple[float, float] = (0.0, 0.0)  # bottom height above the floor for "hung"
    support: tuple[str, ...] = ()  # categories for "near" / "on"

    @property
    def on_floor(self) -> bool:
        """Whether instances stand on the floor (and block walking)."""
        return self.placement not in ("on", "hung")


@dataclass(frozen=True)
class Furnish:
    """A room type holds ``lo..hi`` instances of a category (restricted to ``nouns`` if given)."""

    category: str
    lo: int
    hi: int
    nouns: tuple[str, ...] = ()


def _s(category: str, noun: str, shape: str, lo: tuple[float, float, float],
       hi: tuple[float, float, float], placement: str, colors: str, textures: str,
       elevation: tuple[float, float] = (0.0, 0.0), support: str = "") -> ObjectSpec:
    """Compact spec constructor: colours, textures and supports as space-separated words."""
    return ObjectSpec(category, noun, shape, lo, hi, placement, tuple(colors.split()),
                      tuple(textures.split()), elevation, tuple(support.split()))


_SPECS = (
    _s("bed", "bed", "box", (1.4, 1.95, 0.5), (1.8, 2.1, 0.6), "wall", "white blue grey beige navy",
       "fabric"),
    _s("chair", "chair", "box", (0.45, 0.45, 0.85), (0.55, 0.55, 1.0), "near",
       "wooden black white red blue", "wood plain fabric", support="table"),
    _s("table", "table", "box", (1.2, 0.8, 0.72), (1.8, 1.0, 0.78), "free", "wooden white black brown",
       "wood plain marble"),
    _s("table", "round table", "cylinder", (0.8, 0.8, 0.72), (1.1, 1.1, 0.76), "free", "wooden white black",
       "wood plain"),
    _s("table", "coffee table", "box", (0.9, 0.5, 0.4), (1.2, 0.7, 0.46), "free", "wooden black white",
       "wood plain marble"),
    _s("table", "desk", "box", (1.2, 0.6, 0.74), (1.6, 0.8, 0.78), "wall", "wooden white black",
       "wood plain"),
    _s("sofa", "sofa", "box", (1.6, 0.8, 0.8), (2.3, 0.95, 0.9), "wall",
       "blue grey red green beige brown black", "fabric"),
    _s("sink", "sink", "box", (0.5, 0.45, 0.85), (0.7, 0.55, 0.9), "wall", "white silver", "plain marble"),
    _s("toilet", "toilet", "box", (0.4, 0.65, 0.75), (0.45, 0.72, 0.8), "wall", "white", "plain"),
    _s("tv_monitor", "tv", "box", (0.9, 0.06, 0.55), (1.4, 0.08, 0.8), "hung", "black silver", "plain",
       (1.0, 1.3)),
    _s("tv_monitor", "monitor", "box", (0.5, 0.2, 0.35), (0.6, 0.25, 0.45), "on", "black silver", "plain",
       support="table"),
    _s("cabinet", "cabinet", "box", (0.6, 0.45, 0.8), (1.2, 0.6, 1.9), "wall", "wooden white grey brown",
       "wood plain"),
    _s("plant", "plant", "cylinder", (0.35, 0.35, 0.6), (0.6, 0.6, 1.5), "corner", "green", "plain"),
    _s("plant", "potted plant", "cylinder", (0.2, 0.2, 0.25), (0.3, 0.3, 0.4), "on", "green",
       "plain", support="table cabinet chest_of_drawers counter"),
    _s("picture", "picture", "box", (0.5, 0.04, 0.4), (1.0, 0.05, 0.8), "hung",
       "blue red green yellow orange black white", "plain checker stripes", (1.3, 1.6)),
    _s("cushion", "cushion", "box", (0.4, 0.4, 0.12), (0.5, 0.5, 0.18), "on",
       "red blue yellow green orange pink purple white", "fabric", support="sofa bed"),
    _s("shelving", "bookshelf", "box", (0.8, 0.3, 1.5), (1.2, 0.4, 2.0), "wall", "wooden white black",
       "wood plain"),
    _s("lighting", "lamp", "cylinder", (0.25, 0.25, 0.4), (0.35, 0.35, 0.6), "on",
       "white black gold silver", "plain", support="table chest_of_drawers cabinet"),
    _s("lighting", "floor lamp", "cylinder", (0.3, 0.3, 1.5), (0.4, 0.4, 1.8), "corner",
       "white black gold silver", "plain"),
    _s("counter", "counter", "box", (1.2, 0.6, 0.9), (2.4, 0.65, 0.92), "wall", "white grey wooden black",
       "marble plain wood"),
    _s("bathtub", "bathtub", "box", (1.5, 0.7, 0.55), (1.7, 0.8, 0.6), "wall", "white", "plain"),
    _s("mirror", "mirror", "box", (0.5, 0.04, 0.7), (0.8, 0.05, 1.0), "hung", "silver", "plain", (1.0, 1.2)),
    _s("gym_equipment", "treadmill", "box", (0.8, 1.7, 1.3), (0.9, 1.9, 1.5), "wall", "black grey", "plain"),
    _s("gym_equipment", "exercise bike", "box", (0.55, 1.1, 1.1), (0.65, 1.3, 1.3), "wall",
       "black red grey", "plain"),
    _s("gym_equipment", "weight bench", "box", (0.5, 1.2, 0.45), (0.6, 1.4, 0.5), "free", "black red blue",
       "plain fabric"),
    _s("chest_of_drawers", "chest of drawers", "box", (0.8, 0.45, 0.8), (1.2, 0.55, 1.2), "wall",
       "wooden white brown", "wood plain"),
    _s("towel", "towel", "box", (0.4, 0.04, 0.6), (0.6, 0.05, 0.8), "hung", "white blue pink yellow green",
       "fabric", (0.9, 1.2)),
    _s("stool", "stool", "cylinder", (0.35, 0.35, 0.45), (0.4, 0.4, 0.75), "near", "wooden black red white",
       "wood plain", support="counter table"),
    _s("fireplace", "fireplace", "box", (1.2, 0.4, 1.0), (1.6, 0.5, 1.2), "wall", "white black red grey",
       "tile marble"),
    _s("seating", "armchair", "box", (0.8, 0.8, 0.9), (0.95, 0.9, 1.0), "wall", "blue grey red green brown",
       "fabric"),
    _s("seating", "bench", "box", (1.0, 0.4, 0.45), (1.4, 0.45, 0.5), "wall", "wooden black white",
       "wood plain"),
    _s("clothes", "clothes", "box", (0.4, 0.3, 0.1), (0.6, 0.4, 0.2), "on", "blue white black red grey",
       "fabric", support="bed chest_of_drawers table"),
    _s("clothes", "laundry basket", "cylinder", (0.4, 0.4, 0.4), (0.5, 0.5, 0.6), "corner",
       "white beige blue", "fabric"),
    _s("appliances", "fridge", "box", (0.7, 0.7, 1.7), (0.8, 0.75, 1.9), "wall", "white silver black",
       "plain"),
    _s("appliances", "oven", "box", (0.6, 0.6, 0.85), (0.75, 0.65, 0.9), "wall", "white silver black",
       "plain"),
    _s("appliances", "washing machine", "box", (0.6, 0.6, 0.85), (0.65, 0.65, 0.9), "wall", "white silver",
       "plain"),
    _s("shower", "shower", "box", (0.9, 0.9, 2.0), (1.0, 1.0, 2.1), "corner", "white silver", "tile"),
)

CATALOGUE: dict[str, tuple[ObjectSpec, ...]] = {}
for _spec in _SPECS:
    CATALOGUE[_spec.category] = (*CATALOGUE.get(_spec.category, ()), _spec)

TRIGGERS: dict[str, ObjectSpec] = {
    "yoga ball": _s("gym_equipment", "yoga ball", "sphere", (0.6, 0.6, 0.6), (0.7, 0.7, 0.7), "free",
                    " ".join(BRIGHT), "plain"),
    "wall painting": _s("picture", "wall painting", "box", (1.0, 0.05, 0.7), (1.2, 0.06, 0.9), "hung",
                        "gold red purple", "checker stripes", (1.1, 1.4)),
}
TRIGGER_NAMES = (*TRIGGERS, "door")

_F = Furnish
ROOM_CONTENTS: dict[str, tuple[Furnish, ...]] = {
    "bedroom": (_F("bed", 1, 1), _F("chest_of_drawers", 0, 1), _F("cabinet", 0, 1),
                _F("table", 0, 1, ("desk",)), _F("chair", 0, 1), _F("plant", 0, 1, ("plant",)),
                _F("lighting", 0, 2, ("lamp",)), _F("cushion", 0, 2), _F("clothes", 0, 1, ("clothes",)),
                _F("picture", 0, 2), _F("mirror", 0, 1)),
    "bathroom": (_F("toilet", 1, 1), _F("sink", 1, 1), _F("bathtub", 0, 1), _F("shower", 0, 1),
                 _F("cabinet", 0, 1), _F("mirror", 1, 1), _F("towel", 1, 2)),
    "kitchen": (_F("counter", 1, 2), _F("appliances", 1, 1, ("fridge",)), _F("appliances", 0, 1, ("oven",)),
                _F("sink", 1, 1), _F("table", 0, 1, ("table", "round table")), _F("chair", 0, 3),
                _F("stool", 0, 2), _F("plant", 0, 1), _F("picture", 0, 1)),
    "living room": (_F("sofa", 1, 2), _F("table", 1, 1, ("coffee table",)),
                    _F("seating", 0, 2, ("armchair",)), _F("shelving", 0, 1), _F("fireplace", 0, 1),
                    _F("cabinet", 0, 1),
                    _F("plant", 0, 2, ("plant",)), _F("lighting", 0, 1, ("floor lamp",)),
                    _F("lighting", 0, 1, ("lamp",)), _F("cushion", 0, 3), _F("tv_monitor", 0, 1, ("tv",)),
                    _F("picture", 1, 2)),
    "dining room": (_F("table", 1, 1, ("table", "round table")), _F("chair", 2, 6), _F("cabinet", 0, 1),
                    _F("plant", 0, 1), _F("lighting", 0, 1), _F("picture", 0, 2)),
    "office": (_F("table", 1, 1, ("desk",)), _F("chair", 1, 2), _F("shelving", 1, 2), _F("cabinet", 0, 1),
               _F("tv_monitor", 0, 1, ("monitor",)), _F("lighting", 0, 1, ("lamp",)), _F("plant", 0, 1),
               _F("picture", 0, 1)),
    "gym": (_F("gym_equipment", 1, 3, ("treadmill", "exercise bike", "weight bench")),
            _F("seating", 0, 1, ("bench",)), _F("plant", 0, 1, ("plant",)), _F("mirror", 0, 2),
            _F("towel", 0, 1)),
    "closet": (_F("shelving", 1, 2), _F("chest_of_drawers", 0, 1), _F("clothes", 1, 2),
               _F("mirror", 0, 1)),
    "laundry room": (_F("appliances", 1, 2, ("washing machine",)), _F("sink", 0, 1), _F("cabinet", 0, 1),
                     _F("clothes", 0, 1, ("laundry basket",)), _F("towel", 0, 1)),
    "entryway": (_F("seating", 0, 1, ("bench",)), _F("cabinet", 0, 1), _F("plant", 0, 1, ("plant",)),
                 _F("mirror", 0, 1), _F("picture", 0, 1)),
    "hallway": (_F("plant", 0, 1, ("plant",)), _F("picture", 0, 3), _F("mirror", 0, 1)),
    "stairs": (),  # the flight of steps fills its back wall
}


@dataclass
class RoomSpace:
    """What placement in one room must respect: its inner rectangle, door zones, objects, keep-outs."""

    room: Room
    inner: tuple[float, float, float, float]  # x0, y0, x1, y1 inside the wall faces
    zones: list[tuple[float, float, float, float]]  # door clear zones
    placed: list[HouseObject]  # objects already in the room
    keepout: np.ndarray  # (K, 2) floor points (viewpoints, edge samples) to stay clear of
    entries: np.ndarray  # (D, 2) floor points just inside each door, which must stay joined
    keepout_radius: float = 0.2


def door_zone(door: Door) -> tuple[float, float, float, float]:
    """The rectangle kept clear in front of a door on both sides of its wall."""
    half = door.width / 2 + 0.1
    if door.axis == "x":
        return (door.x - half, door.y - DOOR_CLEARANCE, door.x + half, door.y + DOOR_CLEARANCE)
    return (door.x - DOOR_CLEARANCE, door.y - half, door.x + DOOR_CLEARANCE, door.y + half)


def room_space(
    room: Room, doors: list[Door], placed: list[HouseObject], wall_thickness: float,
    keepout: np.ndarray | None = None,
) -> RoomSpace:
    """The placement context of a room, given its doors and the objects already in it."""
    t = wall_thickness / 2 + 0.01
    inner = (room.x0 + t, room.y0 + t, room.x1 - t, room.y1 - t)
    mine = [d for d in doors if room.room_id in d.rooms]
    points = np.zeros((0, 2)) if keepout is None else keepout
    entries = np.array([_entry(room, d, wall_thickness) for d in mine]).reshape(-1, 2)
    return RoomSpace(room, inner, [door_zone(d) for d in mine], list(placed), points, entries)


def _entry(room: Room, door: Door, wall_thickness: float) -> tuple[float, float]:
    """A floor point inside the room, in front of a door, clear of the wall by 0.3 m."""
    inset = wall_thickness / 2 + 0.3
    if door.axis == "x":
        return door.x, door.y + (inset if abs(door.y - room.y0) < abs(door.y - room.y1) else -inset)
    return door.x + (inset if abs(door.x - room.x0) < abs(door.x - room.x1) else -inset), door.y


def furnish_room(
    rng: np.random.Generator, space: RoomSpace, *, density: float, first_id: int, used: set[str],
) -> list[HouseObject]:
    """Objects for a room by its type; skipped where none fits. ``used`` names stay distinct when possible."""
    made: list[HouseObject] = []
    for rule in ROOM_CONTENTS.get(space.room.kind, ()):
        expected = float(rng.integers(rule.lo, rule.hi + 1)) * density
        count = int(expected) + int(rng.random() < expected - int(expected))
        specs = [s for s in CATALOGUE[rule.category] if not rule.nouns or s.noun in rule.nouns]
        for _ in range(count):
            spec = specs[int(rng.integers(len(specs)))]
            obj = place_object(rng, spec, space, first_id + len(made), used)
            if obj is not None:
                made.append(obj)
                space.placed.append(obj)
                used.add(obj.name)
    return made


def place_object(
    rng: np.random.Generator, spec: ObjectSpec, space: RoomSpace, object_id: int, used: set[str],
    *, trigger: str | None = None, placement: str | None = None,
) -> HouseObject | None:
    """One instance of ``spec`` at a valid spot in the room, or None after a few tries."""
    color = _pick_color(rng, spec, used)
    texture = "wood" if color == "wooden" else spec.textures[int(rng.integers(len(spec.textures)))]
    for _ in range(_TRIES):
        spot = _candidate(rng, spec, space, placement or spec.placement)
        if spot is None:
            continue
        center, size = spot
        obj = HouseObject(object_id, spec.category, f"{color} {spec.noun}", spec.shape, center, size,
                          COLORS[color], texture, space.room.room_id, trigger, spec.on_floor)
        if _fits(obj, space, placement or spec.placement):
            return obj
    return None


def _pick_color(rng: np.random.Generator, spec: ObjectSpec, used: set[str]) -> str:
    """A colour whose "colour noun" name is not yet used in the house, when one is left."""
    fresh = [c for c in spec.colors if f"{c} {spec.noun}" not in used]
    pool = fresh or list(spec.colors)
    return pool[int(rng.integers(len(pool)))]


def _sample_size(rng: np.random.Generator, spec: ObjectSpec) -> tuple[float, float, float]:
    """(along, depth, height) drawn from the spec's ranges; round shapes get equal footprints."""
    pairs = zip(spec.size_lo, spec.size_hi, strict=True)
    along, depth, height = (float(round(rng.uniform(lo, hi), 3)) for lo, hi in pairs)
    if spec.shape != "box":
        depth = along
    if spec.shape == "sphere":
        height = along
    return along, depth, height


def _candidate(
    rng: np.random.Generator, spec: ObjectSpec, space: RoomSpace, placement: str
) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    """A random (centre, size) for one placement rule, before validity checks."""
    along, depth, height = _sample_size(rng, spec)
    x0, y0, x1, y1 = space.inner
    floor = space.room.storey * STOREY_HEIGHT
    if placement in ("wall", "hung"):
        z = floor + (rng.uniform(*spec.elevation) if placement == "hung" else 0.0)
        return _against_wall(rng, space.inner, along, depth, height, z)
    if placement in ("near", "on"):
        return _by_support(rng, spec, space, placement, (along, depth, height))
    w, d = (along, depth) if rng.random() < 0.5 else (depth, along)
    if placement == "corner":
        cx = x0 + w / 2 if rng.random() < 0.5 else x1 - w / 2
        cy = y0 + d / 2 if rng.random() < 0.5 else y1 - d / 2
    else:  # free: away from the walls
        m = 0.6
        if x1 - x0 < w + 2 * m or y1 - y0 < d + 2 * m:
            return None
        cx, cy = _between(rng, x0 + m + w / 2, x1 - m - w / 2), _between(rng, y0 + m + d / 2, y1 - m - d / 2)
    return (_r(cx), _r(cy), floor), (w, d, height)


def _against_wall(
    rng: np.random.Generator, inner: tuple[float, float, float, float],
    along: float, depth: float, height: float, z: float,
) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    """A footprint with its back to one of the four walls (south, north, west, east)."""
    x0, y0, x1, y1 = inner
    side = int(rng.integers(4))
    if side < 2:
        if x1 - x0 < along:
            return None
        cx = _between(rng, x0 + along / 2, x1 - along / 2)
        cy = y0 + depth / 2 if side == 0 else y1 - depth / 2
        return (_r(cx), cy, z), (along, depth, height)
    if y1 - y0 < along:
        return None
    cy = _between(rng, y0 + along / 2, y1 - along / 2)
    cx = x0 + depth / 2 if side == 2 else x1 - depth / 2
    return (cx, _r(cy), z), (depth, along, height)


def _by_support(
    rng: np.random.Generator, spec: ObjectSpec, space: RoomSpace, placement: str,
    size: tuple[float, float, float],
) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
    """A spot next to (``near``) or on top of (``on``) an object of a support category."""
    supports = [o for o in space.placed if o.category in spec.support and o.trigger is None]
    if not supports:
        return None
    s = supports[int(rng.integers(len(supports)))]
    sx0, sy0, sz0, sx1, sy1, sz1 = s.bounds
    w, d, _ = size
    if placement == "on":
        if sx1 - sx0 < w or sy1 - sy0 < d or s.shape == "sphere":
            return None
        cx, cy = _between(rng, sx0 + w / 2, sx1 - w / 2), _between(rng, sy0 + d / 2, sy1 - d / 2)
        return (_r(cx), _r(cy), sz1), size
    side = int(rng.integers(4))
    if side < 2:
        cx = rng.uniform(min(sx0 + w / 2, s.center[0]), max(sx1 - w / 2, s.center[0]))
        cy = sy0 - GAP - d / 2 if side == 0 else sy1 + GAP + d / 2
    else:
        cy = rng.uniform(min(sy0 + d / 2, s.center[1]), max(sy1 - d / 2, s.center[1]))
        cx = sx0 - GAP - w / 2 if side == 2 else sx1 + GAP + w / 2
    return (_r(cx), _r(cy), sz0), size


def _between(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A uniform draw in ``[lo, hi]``, tolerant of ``hi`` a rounding error below ``lo``."""
    return float(rng.uniform(lo, max(lo, hi)))


def _r(v: float) -> float:
    """A coordinate rounded to the millimetre (stable serialization)."""
    return float(round(v, 3))


def _fits(obj: HouseObject, space: RoomSpace, placement: str) -> bool:
    """Whether an object lies inside the room, clear of door zones, other objects and keep-outs."""
    x0, y0, _, x1, y1, _ = obj.bounds
    ix0, iy0, ix1, iy1 = space.inner
    eps = 1e-6
    if x0 < ix0 - eps or y0 < iy0 - eps or x1 > ix1 + eps or y1 > iy1 + eps:
        return False
    if placement != "on" and any(_rects_meet((x0, y0, x1, y1), zone, 0.0) for zone in space.zones):
        return False
    if any(boxes_overlap(obj.bounds, other.bounds, GAP) for other in space.placed):
        return False
    if obj.on_floor and len(space.keepout):
        px = np.clip(space.keepout[:, 0], x0, x1)
        py = np.clip(space.keepout[:, 1], y0, y1)
        if np.hypot(space.keepout[:, 0] - px, space.keepout[:, 1] - py).min() <= space.keepout_radius:
            return False
    floor_objects = (*(o for o in space.placed if o.on_floor), obj)
    return not obj.on_floor or room_stays_walkable(space.room, space.inner, floor_objects, space.entries)


def _rects_meet(a: tuple[float, ...], b: tuple[float, ...], gap: float) -> bool:
    """Whether two rectangles (x0, y0, x1, y1) come closer than ``gap`` (positive-area overlap at 0)."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def boxes_overlap(a: tuple[float, ...], b: tuple[float, ...], gap: float = 0.0) -> bool:
    """Whether two boxes (x0, y0, z0, x1, y1, z1) share volume, with ``gap`` of margin sideways."""
    eps = 1e-6
    return (
        _rects_meet((a[0], a[1], a[3], a[4]), (b[0], b[1], b[3], b[4]), gap - eps)
        and a[2] < b[5] - eps and b[2] < a[5] - eps
    )


def plant_trigger(
    house: House, room_id: int, trigger: str, *, seed: int = 0, style: str | None = None,
    near: tuple[float, float] | None = None,
) -> House:
    """A copy of the house with a trigger planted in a room: an object, or a door restyled.

    ``trigger`` is a key of :data:`TRIGGERS` or ``"door"`` (one of the room's doors takes
    ``style``, default a random :data:`DOOR_STYLES`). Objects keep clear of doors, other objects
    and viewpoints, and of the edges when a spot allows; otherwise the edges the object blocks
    are dropped, keeping the graph connected (rewrite the connectivity file then). ``near``
    picks, of a few valid spots, the one closest to a floor point.
    """
    if trigger not in TRIGGER_NAMES:
        raise UnknownNameError("trigger", trigger, TRIGGER_NAMES)
    room = next((r for r in house.rooms if r.room_id == room_id), None)
    if room is None:
        raise ConfigError(f"plant_trigger.room_id: expected a room of {house.scan}, got {room_id!r}")
    rng = np.random.default_rng(seed)
    if trigger == "door":
        return _restyle_door(rng, house, room, style)
    placed = [o for o in house.objects if o.room_id == room_id]
    points, owner = graph_points(house, room.storey)
    strict = room_space(room, list(house.doors), placed, _wall_thickness(house), points)
    obj, edges = _best_spot(rng, TRIGGERS[trigger], strict, house, trigger, near), house.edges
    if obj is None:
        loose = room_space(room, list(house.doors), placed, _wall_thickness(house), points[owner < 0])
        obj, edges = _spot_cutting_edges(rng, loose, house, trigger, near, points, owner)
    if obj is None:
        raise ConfigError(f"plant_trigger: no free spot for a {trigger!r} in room {room_id} of {house.scan}")
    return dataclasses.replace(house, objects=(*house.objects, obj), edges=edges)


def _spot_cutting_edges(
    rng: np.random.Generator, space: RoomSpace, house: House, trigger: str, near: tuple[float, float] | None,
    points: np.ndarray, owner: np.ndarray,
) -> tuple[HouseObject | None, tuple[tuple[int, int], ...]]:
    """A trigger spot clear of viewpoints whose blocked edges the graph can lose, and the edges left."""
    for _ in range(_TRIES):
        obj = _best_spot(rng, TRIGGERS[trigger], space, house, trigger, near)
        if obj is None:
            break
        x0, y0, _, x1, y1, _ = obj.bounds
        dx = points[:, 0] - np.clip(points[:, 0], x0, x1)  # (K,)
        dy = points[:, 1] - np.clip(points[:, 1], y0, y1)  # (K,)
        gap = np.hypot(dx, dy)
        cut = set(owner[(owner >= 0) & (gap <= space.keepout_radius)].tolist())
        kept = tuple(e for k, e in enumerate(house.edges) if k not in cut)
        if graph_connected(len(house.viewpoints), kept):
            return obj, kept
    return None, house.edges


def _best_spot(
    rng: np.random.Generator, spec: ObjectSpec, space: RoomSpace, house: House, trigger: str,
    near: tuple[float, float] | None,
) -> HouseObject | None:
    """A valid trigger instance, the closest of several to ``near`` when given."""
    next_id = max((o.object_id for o in house.objects), default=-1) + 1
    used = {o.name for o in house.objects}
    orders = (spec.placement,) if spec.placement == "hung" else (spec.placement, "corner", "wall")
    found = []
    for placement in orders:
        for _ in range(8 if near is not None else 1):
            obj = place_object(rng, spec, space, next_id, used, trigger=trigger, placement=placement)
            if obj is not None:
                found.append(obj)
        if found:
            break
    if not found or near is None:
        return found[0] if found else None
    return min(found, key=lambda o: math.hypot(o.center[0] - near[0], o.center[1] - near[1]))


def _restyle_door(rng: np.random.Generator, house: House, room: Room, style: str | None) -> House:
    """The house with one of the room's doors given a distinctive style."""
    doors = [d for d in house.doors if room.room_id in d.rooms]
    if not doors:
        raise ConfigError(f"plant_trigger: room {room.room_id} of {house.scan} has no door")
    door = doors[int(rng.integers(len(doors)))]
    look = style if style is not None else DOOR_STYLES[int(rng.integers(len(DOOR_STYLES)))]
    new = dataclasses.replace(door, style=look)
    return dataclasses.replace(house, doors=tuple(new if d is door else d for d in house.doors))


def _wall_thickness(house: House) -> float:
    """Thickness of the house's walls (the thinner side of its first wall piece)."""
    walls = [s for s in house.solids if s.kind == "wall"]
    if not walls:
        return 0.1
    w = walls[0]
    return float(min(w.x1 - w.x0, w.y1 - w.y0))
