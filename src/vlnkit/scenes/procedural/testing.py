"""Small hand-built houses for tests and benchmarks, independent of the generator.

``two_room_house`` is a fixed 2-room house (a door, a box, a cylinder, a sphere, a wall
picture, a bed) whose coordinates tests can reason about; ``grid_house`` is a seeded grid of
furnished rooms of about the size of a generated house, for timing the renderer.
"""

from __future__ import annotations

import numpy as np

from vlnkit.scenes.procedural.house import (
    CAMERA_HEIGHT,
    CEILING_HEIGHT,
    DOOR_HEIGHT,
    TEXTURES,
    Color,
    Door,
    House,
    HouseObject,
    Room,
    Solid,
    Viewpoint,
)

WALL = 0.1  # wall thickness, centred on the room edges
WALL_COLOR: Color = (0.7, 0.7, 0.68)


def wall_line(axis: str, at: float, start: float, end: float,
              doors: list[tuple[float, float]]) -> list[Solid]:
    """Wall pieces and lintels along a line (axis "x": y = at, x from start to end) with door openings."""
    pieces, cursor = [], start
    spans = sorted((c - w / 2, c + w / 2) for c, w in doors)
    for a, b in spans:
        pieces.append((cursor, a, 0.0, CEILING_HEIGHT, "wall"))
        pieces.append((a, b, DOOR_HEIGHT, CEILING_HEIGHT, "lintel"))
        cursor = b
    pieces.append((cursor, end, 0.0, CEILING_HEIGHT, "wall"))
    out = []
    for a, b, z0, z1, kind in pieces:
        if b - a <= 1e-6:
            continue
        lo, hi = (a, at - WALL / 2), (b, at + WALL / 2)
        if axis == "y":
            lo, hi = (at - WALL / 2, a), (at + WALL / 2, b)
        out.append(Solid(lo[0], lo[1], z0, hi[0], hi[1], z1, WALL_COLOR, "plain", kind))
    return out


def _obj(oid: int, cat: str, shape: str, center: tuple, size: tuple, color: Color, tex: str, room: int,
         on_floor: bool = True) -> HouseObject:
    """A HouseObject with its name made of its colour-free category."""
    name = cat.replace("_", " ")
    return HouseObject(oid, cat, name, shape, center, size, color, tex, room, on_floor=on_floor)


def two_room_house(door_style: str = "plain") -> House:
    """Living room x 0..5 and bedroom x 5..9 (y 0..4), joined by a 1 m door at (5, 2)."""
    rooms = (
        Room(0, "living room", 0, 0.0, 0.0, 5.0, 4.0, (0.45, 0.28, 0.14), "wood", (0.85, 0.78, 0.6), "plain"),
        Room(1, "bedroom", 0, 5.0, 0.0, 9.0, 4.0, (0.35, 0.4, 0.3), "carpet", (0.45, 0.6, 0.8), "stripes"),
    )
    ends_x, ends_y = (-WALL / 2, 9 + WALL / 2), (WALL / 2, 4 - WALL / 2)
    solids = (wall_line("x", 0.0, *ends_x, []) + wall_line("x", 4.0, *ends_x, [])
              + wall_line("y", 0.0, *ends_y, []) + wall_line("y", 9.0, *ends_y, [])
              + wall_line("y", 5.0, *ends_y, [(2.0, 1.0)]))
    objects = (
        _obj(0, "table", "box", (1.3, 3.0, 0.0), (1.2, 0.7, 0.75), (0.5, 0.3, 0.15), "wood", 0),
        _obj(1, "plant", "cylinder", (3.8, 3.3, 0.0), (0.5, 0.5, 0.9), (0.15, 0.5, 0.15), "fabric", 0),
        _obj(2, "gym_equipment", "sphere", (2.5, 1.0, 0.0), (0.6, 0.6, 0.6), (0.9, 0.2, 0.6), "plain", 0),
        _obj(3, "picture", "box", (2.5, 4.0 - WALL / 2 - 0.015, 1.2), (0.9, 0.03, 0.6), (0.2, 0.3, 0.8),
             "checker", 0, on_floor=False),
        _obj(4, "bed", "box", (7.5, 3.2, 0.0), (2.0, 1.4, 0.6), (0.8, 0.8, 0.85), "fabric", 1),
    )
    doors = (Door(0, 5.0, 2.0, 0, "y", 1.0, (0, 1), door_style),)
    viewpoints = (Viewpoint("vp0", 2.5, 2.0, CAMERA_HEIGHT, 0), Viewpoint("vp1", 7.0, 1.2, CAMERA_HEIGHT, 1),
                  Viewpoint("vp2", 5.0, 2.0, CAMERA_HEIGHT, 0, at_door=0))
    return House("two_room", 0, 1, rooms, tuple(solids), doors, objects, viewpoints, ((0, 2), (1, 2)),
                 (0.0, 0.0, 9.0, 4.0))


CATEGORIES_BY_SHAPE = {
    "box": ("table", "cabinet", "sofa", "bed", "chest_of_drawers", "tv_monitor", "counter"),
    "cylinder": ("plant", "stool", "lighting", "toilet"),
    "sphere": ("gym_equipment",),
}


def _random_objects(rng: np.random.Generator, room: Room, first_id: int, count: int) -> list[HouseObject]:
    """``count`` floor objects at random places inside a room, away from its walls."""
    out = []
    for i in range(count):
        shape = str(rng.choice(["box", "box", "box", "cylinder", "sphere"]))
        cat = str(rng.choice(CATEGORIES_BY_SHAPE[shape]))
        sx, sy = (float(s) for s in rng.uniform(0.4, 1.4, 2))
        sz = float(rng.uniform(0.4, 1.2))
        if shape != "box":
            sx = sy = min(sx, sy, 0.8)
            sz = sx if shape == "sphere" else sz
        x = float(rng.uniform(room.x0 + 0.3 + sx / 2, room.x1 - 0.3 - sx / 2))
        y = float(rng.uniform(room.y0 + 0.3 + sy / 2, room.y1 - 0.3 - sy / 2))
        color = tuple(float(c) for c in rng.uniform(0.1, 0.9, 3))
        out.append(_obj(first_id + i, cat, shape, (x, y, 0.0), (sx, sy, sz), color,  # type: ignore[arg-type]
                        str(rng.choice(TEXTURES)), room.room_id))
    return out


def _grid_rooms(rng: np.random.Generator, nx: int, ny: int, size: float) -> list[Room]:
    """An nx x ny grid of square rooms with random colours and textures."""
    rooms = []
    for j in range(ny):
        for i in range(nx):
            floor, wall = (tuple(float(c) for c in rng.uniform(0.2, 0.9, 3)) for _ in range(2))
            rooms.append(Room(j * nx + i, "bedroom", 0, i * size, j * size, (i + 1) * size, (j + 1) * size,
                              floor, str(rng.choice(TEXTURES)), wall, str(rng.choice(TEXTURES))))  # type: ignore[arg-type]
    return rooms


def grid_house(nx: int = 4, ny: int = 4, size: float = 4.0, objects_per_room: int = 5,
               seed: int = 0) -> House:
    """A seeded nx x ny grid of furnished rooms, every neighbouring pair joined by a door."""
    rng = np.random.default_rng(seed)
    rooms = _grid_rooms(rng, nx, ny, size)
    solids: list[Solid] = []
    doors: list[Door] = []
    for j in range(ny + 1):  # walls along x at y = j * size, doors to the room above
        inner = 0 < j < ny
        spans = [((i + 0.5) * size, 1.0) for i in range(nx)] if inner else []
        solids += wall_line("x", j * size, -WALL / 2, nx * size + WALL / 2, spans)
        doors += [Door(len(doors) + i, (i + 0.5) * size, j * size, 0, "x", 1.0,
                       ((j - 1) * nx + i, j * nx + i)) for i in range(nx) if inner]
    for i in range(nx + 1):
        inner = 0 < i < nx
        spans = [((j + 0.5) * size, 1.0) for j in range(ny)] if inner else []
        solids += wall_line("y", i * size, WALL / 2, ny * size - WALL / 2, spans)
        doors += [Door(len(doors) + j, i * size, (j + 0.5) * size, 0, "y", 1.0,
                       (j * nx + i - 1, j * nx + i)) for j in range(ny) if inner]
    objects: list[HouseObject] = []
    for room in rooms:
        objects += _random_objects(rng, room, len(objects), objects_per_room)
    vps = tuple(Viewpoint(f"vp{r.room_id}", *r.center, CAMERA_HEIGHT, r.room_id) for r in rooms)
    return House(f"grid{seed}", seed, 1, tuple(rooms), tuple(solids), tuple(doors), tuple(objects), vps,
                 (), (0.0, 0.0, nx * size, ny * size))
