"""Exact ray casting against a house's primitives, vectorized over pixels.

A house is compiled once into flat float32 arrays (``SceneArrays``): axis-aligned boxes (wall
pieces, lintels, stair steps, box objects, door trims), vertical cylinders, spheres, and per
storey one floor and one ceiling plane clipped to the rooms through a 5 cm room-id grid.

``cast`` works like a z-buffer: every primitive's bounding box is projected to a screen
rectangle (clipped at the near plane), primitives outside the view are dropped (frustum
culling), the rest are visited front to back, and a primitive is skipped when everything
already drawn in its rectangle is nearer than its nearest point (occlusion culling). Inside a
rectangle the exact ray/primitive intersection runs on all its pixels at once. Ray directions
have a unit component along the optical axis, so the ray parameter *is* the z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vlnkit.scenes.procedural.coords import storeys_of
from vlnkit.scenes.procedural.doors import door_boxes
from vlnkit.scenes.procedural.house import CEILING_HEIGHT, STOREY_HEIGHT, House
from vlnkit.scenes.procedural.semantics import CEILING, FLOOR, STAIRS, WALL, category_index
from vlnkit.scenes.procedural.textures import texture_index

BOX, CYLINDER, SPHERE, PLANE = 0, 1, 2, 3
OWN, ROOM_WALL, ROOM_FLOOR, ROOM_CEILING = 0, 1, 2, 3  # where a surface takes its colour from
NEAR = 0.01  # metres: the near clipping distance
GRID_CELL = 0.05  # metres: resolution of the room-id lookup grid
CEILING_TINT = 0.15  # how much of its room's wall colour a ceiling takes
LAMP_DROP = 0.4  # metres from the ceiling down to a room's light
_CORNERS = np.array([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=bool)  # (8, 3)
_EDGES = np.array([(i, i | 1 << a) for i in range(8) for a in range(3) if not i >> a & 1])  # (12, 2)


@dataclass(frozen=True, eq=False)
class SceneArrays:
    """A house compiled for rendering: one row per primitive, material and lamp tables, room grid."""

    kind: np.ndarray  # (P,) int8: BOX, CYLINDER, SPHERE or PLANE
    lo: np.ndarray  # (P, 3) float32 bounding-box minimum (planes: the storey's room extent)
    hi: np.ndarray  # (P, 3) float32 bounding-box maximum
    center: np.ndarray  # (P, 3) float32: cylinder axis x, y (z unused); sphere centre
    radius: np.ndarray  # (P,) float32
    category: np.ndarray  # (P,) int16 index into CATEGORIES
    instance: np.ndarray  # (P,) int32: object_id + 1, 0 for structure
    door: np.ndarray  # (P,) int16: door_id + 1 on a door's casing and arch pieces, 0 elsewhere
    surface: np.ndarray  # (P,) int8: OWN, ROOM_WALL, ROOM_FLOOR or ROOM_CEILING
    mat_color: np.ndarray  # (3, M) float32 linear RGB: P own materials, then R walls, R floors, R ceilings
    mat_texture: np.ndarray  # (M,) int16 index into textures.ALL_TEXTURES
    grid: np.ndarray  # (S, GY, GX) int16: room index + 1 at each 5 cm cell, 0 outside (0.5 m margin)
    grid_origin: tuple[float, float]  # x, y of the grid's corner
    room_ids: np.ndarray  # (R,) int32 Room.room_id per room index
    lamp: np.ndarray  # (3, R + 1) float32 ceiling-light position per room index + 1 (column 0 unused)
    lamp_power: np.ndarray  # (R + 1,) float32, 0 for "no room"

    @property
    def mid(self) -> np.ndarray:
        """(3, P) bounding-box centres, axis-major for fast per-axis gathers."""
        return self._axis_major[0]

    @property
    def half(self) -> np.ndarray:
        """(3, P) bounding-box half extents, axis-major."""
        return self._axis_major[1]

    @cached_property
    def _axis_major(self) -> tuple[np.ndarray, np.ndarray]:
        return ((self.lo + self.hi) / 2).T.copy(), ((self.hi - self.lo) / 2).T.copy()

    def material(self, k: np.ndarray, room: np.ndarray) -> np.ndarray:
        """(N,) material rows of hits on primitives k (N,) facing rooms ``room`` (N,) (index + 1)."""
        surf = self.surface[k]  # (N,)
        rooms = len(self.room_ids)
        by_room = len(self.kind) + (surf.astype(np.intp) - 1) * rooms + room - 1
        return np.where((surf > 0) & (room > 0), by_room, k)


def _row(kind: int, lo: tuple, hi: tuple, cat: int, inst: int, color: tuple, tex: str, surf: int,
         door: int = 0) -> dict:
    """One primitive record before packing (``door``: door_id + 1 of a door trim, else 0)."""
    return {"kind": kind, "lo": lo, "hi": hi, "center": (0.0, 0.0, 0.0), "radius": 0.0, "category": cat,
            "instance": inst, "color": color, "texture": texture_index(tex), "surface": surf, "door": door}


def _solid_rows(house: House) -> list[dict]:
    """Records of the walls, lintels and stair steps, and of the derived door trims."""
    rows = []
    for s in house.solids:
        cat, surf = (STAIRS, OWN) if s.kind == "stairs" else (WALL, ROOM_WALL)
        rows.append(_row(BOX, (s.x0, s.y0, s.z0), (s.x1, s.y1, s.z1), cat, 0, s.color, s.texture, surf))
    for door in house.doors:  # doors in house order: the primitive order (and every render) as before
        for lo, hi, color, tex in door_boxes(house, door):
            rows.append(_row(BOX, lo, hi, category_index("door"), 0, color, tex, OWN, door.door_id + 1))
    return rows


def _object_rows(house: House) -> list[dict]:
    """Records of the objects: boxes, vertical cylinders and spheres."""
    rows = []
    for o in house.objects:
        x0, y0, z0, x1, y1, z1 = o.bounds
        kind = {"cylinder": CYLINDER, "sphere": SPHERE}.get(o.shape, BOX)
        row = _row(kind, (x0, y0, z0), (x1, y1, z1), category_index(o.category), o.object_id + 1,
                   o.color, o.texture, OWN)
        row["center"] = (o.center[0], o.center[1], o.center[2] + o.size[2] / 2)
        row["radius"] = o.size[0] / 2
        if kind == SPHERE:  # the largest sphere centred in the object's box
            r, c = min(o.size) / 2, row["center"]
            row.update(radius=r, lo=tuple(v - r for v in c), hi=tuple(v + r for v in c))
        rows.append(row)
    return rows


def _plane_rows(house: House) -> list[dict]:
    """Records of each storey's floor and ceiling planes, bounded by its rooms."""
    rows = []
    for k in sorted({r.storey for r in house.rooms}):
        rooms = [r for r in house.rooms if r.storey == k]
        x0, y0 = min(r.x0 for r in rooms), min(r.y0 for r in rooms)
        x1, y1 = max(r.x1 for r in rooms), max(r.y1 for r in rooms)
        for z, cat, surf in ((k * STOREY_HEIGHT, FLOOR, ROOM_FLOOR),
                             (k * STOREY_HEIGHT + CEILING_HEIGHT, CEILING, ROOM_CEILING)):
            rows.append(_row(PLANE, (x0, y0, z), (x1, y1, z), cat, 0, (0.9, 0.9, 0.88), "plain", surf))
    return rows


def _room_grid(house: House, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
    """(S, GY, GX) room index + 1 per 5 cm cell of every storey, and the grid's corner.

    The grid covers every primitive's bounds (lo, hi: (P, 3)) with a 0.5 m margin, so any hit
    point, nudged back a little, falls inside it.
    """
    x0 = min([r.x0 for r in house.rooms] + lo[:, 0].tolist() + [0.0]) - 0.5
    y0 = min([r.y0 for r in house.rooms] + lo[:, 1].tolist() + [0.0]) - 0.5
    gx = int(np.ceil((max([r.x1 for r in house.rooms] + hi[:, 0].tolist() + [0.0]) + 0.5 - x0) / GRID_CELL))
    gy = int(np.ceil((max([r.y1 for r in house.rooms] + hi[:, 1].tolist() + [0.0]) + 0.5 - y0) / GRID_CELL))
    storeys = max([house.storeys, 1] + [r.storey + 1 for r in house.rooms])
    grid = np.zeros((storeys, gy, gx), np.int16)
    for i, r in enumerate(house.rooms):
        ix0, ix1 = round((r.x0 - x0) / GRID_CELL), round((r.x1 - x0) / GRID_CELL)
        iy0, iy1 = round((r.y0 - y0) / GRID_CELL), round((r.y1 - y0) / GRID_CELL)
        grid[r.storey, iy0:iy1, ix0:ix1] = i + 1
    return grid, (x0, y0)


def _materials(house: House, rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(3, M) colours and (M,) textures: each primitive's own, then per room wall, floor, ceiling."""
    walls = [r.wall_color for r in house.rooms]
    ceilings = [tuple(0.9 * (1 - CEILING_TINT) + c * CEILING_TINT for c in w) for w in walls]
    colors = [r["color"] for r in rows] + walls + [r.floor_color for r in house.rooms] + ceilings
    textures = ([r["texture"] for r in rows] + [texture_index(r.wall_texture) for r in house.rooms]
                + [texture_index(r.floor_texture) for r in house.rooms] + [0] * len(house.rooms))
    return np.asarray(colors, np.float32).reshape(-1, 3).T.copy(), np.asarray(textures, np.int16)


def _lamps(house: House) -> tuple[np.ndarray, np.ndarray]:
    """(3, R + 1) ceiling-light positions and (R + 1,) powers, column 0 standing for "no room"."""
    pos = [(0.0, 0.0, 0.0)] + [(*r.center, r.storey * STOREY_HEIGHT + CEILING_HEIGHT - LAMP_DROP)
                               for r in house.rooms]
    return np.asarray(pos, np.float32).T.copy(), np.asarray([0.0] + [1.0] * len(house.rooms), np.float32)


def compile_scene(house: House) -> SceneArrays:
    """Pack a house's geometry and appearance into the arrays ``cast`` and the shader read."""
    rows = _solid_rows(house) + _object_rows(house) + _plane_rows(house)
    col = {key: [r[key] for r in rows] for key in rows[0]} if rows else {}

    def arr(key: str, dtype: type, shape: tuple[int, ...] = ()) -> np.ndarray:
        return np.asarray(col.get(key, []), dtype=dtype).reshape((len(rows), *shape))

    grid, origin = _room_grid(house, arr("lo", np.float32, (3,)), arr("hi", np.float32, (3,)))
    mat_color, mat_texture = _materials(house, rows)
    lamp, lamp_power = _lamps(house)
    return SceneArrays(
        kind=arr("kind", np.int8), lo=arr("lo", np.float32, (3,)), hi=arr("hi", np.float32, (3,)),
        center=arr("center", np.float32, (3,)), radius=arr("radius", np.float32),
        category=arr("category", np.int16), instance=arr("instance", np.int32), door=arr("door", np.int16),
        surface=arr("surface", np.int8), mat_color=mat_color, mat_texture=mat_texture, grid=grid,
        grid_origin=origin, room_ids=np.array([r.room_id for r in house.rooms], np.int32),
        lamp=lamp, lamp_power=lamp_power,
    )


def room_lookup(scene: SceneArrays, x: np.ndarray, y: np.ndarray, z: np.ndarray | float,
                clip: bool = False) -> np.ndarray:
    """(N,) room index + 1 (0 = none) at points (x, y, z) (N,), the storey taken from z.

    Points must lie within the grid (any primitive's bounds, nudged) unless ``clip`` is set.
    """
    depth, gy, gx = scene.grid.shape
    storey = np.minimum(storeys_of(z, rule="within"), depth - 1)  # (N,) a wall's top stays on its storey
    fx = (x - scene.grid_origin[0]) * (1 / GRID_CELL)  # (N,) fractional cell coordinates
    fy = (y - scene.grid_origin[1]) * (1 / GRID_CELL)
    if clip:
        fx = np.minimum(np.maximum(fx, 0), gx - 1)
        fy = np.minimum(np.maximum(fy, 0), gy - 1)
    return scene.grid.ravel()[(storey * gy + fy.astype(np.intp)) * gx + fx.astype(np.intp)]


@dataclass(frozen=True)
class Rays:
    """The rays of one view: origin, per-pixel directions (unit optical-axis component)."""

    origin: np.ndarray  # (3,) float64
    basis: np.ndarray  # (3, 3) rows: right, up, forward (world coordinates)
    d: np.ndarray  # (3, H, W) float32 direction components
    inv: np.ndarray  # (3, H, W) float32 reciprocal components
    length: np.ndarray  # (H, W) float32 length of each direction (ray length per metre of z-depth)
    focal: tuple[float, float]  # fx, fy in pixels


def camera_basis(heading: float, elevation: float) -> np.ndarray:
    """(3, 3) rows right, up, forward of a camera (heading clockwise from +y, elevation up)."""
    sh, ch, se, ce = np.sin(heading), np.cos(heading), np.sin(elevation), np.cos(elevation)
    forward = (sh * ce, ch * ce, se)
    right = (ch, -sh, 0.0)
    up = (-sh * se, -ch * se, ce)
    return np.array([right, up, forward], dtype=np.float64)


def make_rays(origin: np.ndarray, basis: np.ndarray, width: int, height: int, fx: float, fy: float) -> Rays:
    """Rays through the pixel centres of a pinhole camera with square pixels."""
    au = ((np.arange(width) + 0.5 - width / 2) / fx).astype(np.float32)  # (W,)
    av = ((height / 2 - np.arange(height) - 0.5) / fy).astype(np.float32)  # (H,)
    b = basis.astype(np.float32)
    right, up, forward = (row[:, None, None] for row in b)  # (3, 1, 1) each
    d = forward + au[None, None, :] * right + av[None, :, None] * up  # (3, H, W)
    length = np.sqrt(1 + au[None, :] ** 2 + av[:, None] ** 2)  # (H, W)
    d[np.abs(d) < 1e-9] = 1e-9  # (3, H, W); keeps 1 / d finite
    return Rays(np.asarray(origin, np.float64), basis, d, np.float32(1.0) / d, length, (fx, fy))


def screen_rects(scene: SceneArrays, rays: Rays, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) pixel rectangles u0, v0, u1, v1 of every primitive's box, and (P,) nearest z-depths."""
    corners = np.where(_CORNERS[None], scene.hi[:, None, :], scene.lo[:, None, :])  # (P, 8, 3)
    cam = (corners - rays.origin) @ rays.basis.T  # (P, 8, 3): x right, y up, z forward
    a, b = cam[:, _EDGES[:, 0]], cam[:, _EDGES[:, 1]]  # (P, 12, 3)
    za, zb = a[..., 2] - NEAR, b[..., 2] - NEAR
    cross = za * zb < 0  # (P, 12) edges that pierce the near plane
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(cross, za / (za - zb), 0.0)
    pts = np.concatenate([cam, a + s[..., None] * (b - a)], axis=1)  # (P, 20, 3)
    valid = np.concatenate([cam[..., 2] >= NEAR, cross], axis=1)  # (P, 20)
    z = np.maximum(pts[..., 2], NEAR)
    px = width / 2 + rays.focal[0] * pts[..., 0] / z  # (P, 20)
    py = height / 2 - rays.focal[1] * pts[..., 1] / z
    inf = np.inf
    rect = np.stack([
        np.floor(np.where(valid, px, inf).min(1)), np.floor(np.where(valid, py, inf).min(1)),
        np.ceil(np.where(valid, px, -inf).max(1)), np.ceil(np.where(valid, py, -inf).max(1)),
    ], axis=1)  # (P, 4)
    rect = np.nan_to_num(rect, posinf=-1, neginf=-1)
    rect = np.clip(rect, 0, [width, height, width, height]).astype(np.int64)
    return rect, np.where(valid, z, inf).min(1)


def _hit_box(scene: SceneArrays, k: int, o: np.ndarray, rays: Rays, sl: tuple) -> np.ndarray:
    """Entering ray parameter of box k on a pixel block (inf where missed)."""
    lo, hi = scene.lo[k] - o, scene.hi[k] - o  # (3,)
    t0, t1 = lo[0] * rays.inv[0][sl], hi[0] * rays.inv[0][sl]  # (h, w)
    tn, tf = np.minimum(t0, t1), np.maximum(t0, t1)
    for axis in (1, 2):
        inv = rays.inv[axis][sl]  # (h, w)
        t0, t1 = lo[axis] * inv, hi[axis] * inv
        np.maximum(tn, np.minimum(t0, t1), out=tn)
        np.minimum(tf, np.maximum(t0, t1), out=tf)
    tn[tf < tn] = np.inf
    return tn


def _solve_entry(a: np.ndarray, half_b: np.ndarray, c: np.ndarray | float) -> np.ndarray:
    """Smaller root of a t^2 + 2 half_b t + c = 0 (inf where there is none)."""
    disc = half_b * half_b - a * c  # (h, w)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-half_b - np.sqrt(disc)) / a
    t[~(disc >= 0)] = np.inf
    return t


def _hit_cylinder(scene: SceneArrays, k: int, o: np.ndarray, rays: Rays, sl: tuple) -> np.ndarray:
    """Entering ray parameter of vertical cylinder k (side or caps) on a pixel block."""
    dx, dy, dz = rays.d[0][sl], rays.d[1][sl], rays.d[2][sl]  # (h, w)
    ox, oy = o[0] - scene.center[k, 0], o[1] - scene.center[k, 1]
    r2, z0, z1 = scene.radius[k] ** 2, scene.lo[k, 2], scene.hi[k, 2]
    t = _solve_entry(dx * dx + dy * dy, ox * dx + oy * dy, ox * ox + oy * oy - r2)
    z = o[2] + t * dz
    t[(z < z0) | (z > z1)] = np.inf
    for zc in (z1,) if o[2] > z1 else (z0,) if o[2] < z0 else ():
        tc = (zc - o[2]) * rays.inv[2][sl]
        inside = (ox + tc * dx) ** 2 + (oy + tc * dy) ** 2 <= r2
        np.minimum(t, np.where(inside & (tc > 0), tc, np.inf), out=t)
    return t


def _hit_sphere(scene: SceneArrays, k: int, o: np.ndarray, rays: Rays, sl: tuple) -> np.ndarray:
    """Entering ray parameter of sphere k on a pixel block."""
    dx, dy, dz = rays.d[0][sl], rays.d[1][sl], rays.d[2][sl]  # (h, w)
    oc = o - scene.center[k]  # (3,)
    a = dx * dx + dy * dy + dz * dz
    return _solve_entry(a, oc[0] * dx + oc[1] * dy + oc[2] * dz, float(oc @ oc) - scene.radius[k] ** 2)


_HIT = {BOX: _hit_box, CYLINDER: _hit_cylinder, SPHERE: _hit_sphere}


def _draw_planes(scene: SceneArrays, rays: Rays, keep: np.ndarray, depth: np.ndarray,
                 prim: np.ndarray) -> None:
    """Draw the floor planes seen from above and the ceilings seen from below, clipped to rooms."""
    o = rays.origin
    inv_z = rays.inv[2][:, 0]  # (H,): cameras never roll, so d_z is constant along a row
    for k in np.flatnonzero((scene.kind == PLANE) & keep):
        z = float(scene.lo[k, 2])
        floor = scene.surface[k] == ROOM_FLOOR
        rows = np.flatnonzero((z - o[2]) * inv_z > NEAR)  # rows whose rays meet the plane ahead
        if floor != (o[2] > z) or not len(rows):
            continue
        band = slice(rows[0], rows[-1] + 1)
        t = ((z - o[2]) * inv_z[band])[:, None]  # (h, 1)
        x, y = o[0] + t * rays.d[0][band], o[1] + t * rays.d[1][band]  # (h, W) hit points
        room = room_lookup(scene, x.ravel(), y.ravel(), z + (0.01 if floor else -0.01), clip=True)
        hit = (room.reshape(x.shape) > 0) & (t < depth[band])
        np.copyto(depth[band], t, where=hit)
        np.copyto(prim[band], k, where=hit)


def cast(scene: SceneArrays, rays: Rays, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest z-depth (H, W) float32 (inf = nothing) and primitive index (H, W) int32 (-1 = none)."""
    _, height, width = rays.d.shape
    depth = np.full((height, width), np.inf, np.float32)
    prim = np.full((height, width), -1, np.int32)
    _draw_planes(scene, rays, keep, depth, prim)
    rect, zmin = screen_rects(scene, rays, width, height)
    on_screen = (rect[:, 2] > rect[:, 0]) & (rect[:, 3] > rect[:, 1])  # (P,) frustum culling
    order = np.flatnonzero(keep & (scene.kind != PLANE) & on_screen)
    o = rays.origin.astype(np.float32)
    for k in order[np.argsort(zmin[order], kind="stable")]:
        u0, v0, u1, v1 = rect[k]
        sl = (slice(v0, v1), slice(u0, u1))
        dblock = depth[sl]
        if dblock.max() < zmin[k]:
            continue  # everything in its rectangle is already nearer
        t = _HIT[int(scene.kind[k])](scene, int(k), o, rays, sl)
        hit = (t > NEAR) & (t < dblock)
        np.copyto(dblock, t, where=hit)
        np.copyto(prim[sl], k, where=hit)
    return depth, prim
