"""Colour of ray hits: surface normal, room, material, procedural texture and lighting.

Arrays are laid out structure-of-arrays, ``(3, N)`` for N hit points, because numpy gathers
and arithmetic on contiguous 1-D rows are several times faster than on ``(N, 3)`` rows.
A hit point takes the room it faces (the point nudged back along its ray): walls, floors and
ceilings get that room's colours and textures, and every surface is lit by that room's
ceiling light only, so light never leaks through walls.
"""

from __future__ import annotations

import numpy as np

from vlnkit.scenes.procedural.raycast import CYLINDER, PLANE, SPHERE, SceneArrays, room_lookup
from vlnkit.scenes.procedural.textures import apply_textures

NUDGE = 0.03  # metres a hit point is moved back along its ray to find the room it faces
AMBIENT, LAMP, FILL = 0.3, 1.25, 0.2  # light from everywhere, the room's lamp, a fixed direction
BOUNCE = 0.3  # extra light on downward faces (ceilings, undersides), as if reflected by the floor
LAMP_FALLOFF = 0.05  # lamp light / (1 + LAMP_FALLOFF * distance^2)
HAZE = 0.02  # colour / (1 + HAZE * depth): far surfaces fade a little
FILL_DIR = np.array([0.35, -0.25, 0.9], np.float32) / np.float32(np.sqrt(0.35**2 + 0.25**2 + 0.9**2))
SKY = np.array([0.62, 0.72, 0.85], np.float32)  # linear RGB of pixels that hit nothing
_SRGB = (np.linspace(0, 1, 1 << 14) ** (1 / 2.2) * 255 + 0.5).astype(np.uint8)  # 14-bit lookup


def to_srgb(linear: np.ndarray) -> np.ndarray:
    """uint8 sRGB (gamma 2.2) of linear colours, clipped to [0, 1]."""
    scaled = np.minimum(np.maximum(linear * ((1 << 14) - 1) + 0.5, 0), (1 << 14) - 1)
    return _SRGB[scaled.astype(np.int32)]


def _box_frame(scene: SceneArrays, k: np.ndarray, p: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """Normals (3, N) and texture coordinates u, v (N,) of hits on box faces or planes."""
    mid, half = scene.mid, scene.half  # (3, P)
    gap = [half[a][k] - np.abs(p[a] - mid[a][k]) for a in range(3)]  # (N,) each: depth inside the slab
    gap[2][scene.kind[k] == PLANE] = -1.0
    on_x = (gap[0] <= gap[1]) & (gap[0] <= gap[2])  # (N,) the face the ray entered
    on_z = ~on_x & (gap[2] < gap[1])
    on_y = ~on_x & ~on_z
    n = np.zeros_like(p)  # (3, N)
    for a, on in enumerate((on_x, on_y, on_z)):
        n[a] = np.where(on, -np.sign(d[a]), 0)
    return n, np.where(on_x, p[1], p[0]), np.where(on_z, p[1], p[2])


def surface_frame(scene: SceneArrays, k: np.ndarray, p: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """Unit normals (3, N) and texture coordinates u, v (N,) of hits p (3, N) on primitives k."""
    n, u, v = _box_frame(scene, k, p, d)
    kind = scene.kind[k]
    r = np.flatnonzero((kind == CYLINDER) | (kind == SPHERE))  # (M,) hits on round primitives
    if len(r):
        kr = k[r]
        rel = p[:, r] - scene.center[kr].T  # (3, M)
        radius = scene.radius[kr]
        sphere = kind[r] == SPHERE
        rim = np.minimum(np.abs(p[2, r] - scene.lo[kr, 2]), np.abs(p[2, r] - scene.hi[kr, 2]))  # (M,)
        cap = ~sphere & (rim < 2e-3)
        rel[2] = np.where(sphere, rel[2], 0)
        n[:, r] = np.where(cap, [[0], [0], [1]] * -np.sign(d[2, r]), rel / radius)
        u[r] = np.where(cap, p[0, r], np.arctan2(rel[1], rel[0]) * radius)
        v[r] = np.where(cap, p[1, r], p[2, r])
    return n, u, v


def lighting(scene: SceneArrays, p: np.ndarray, n: np.ndarray, room: np.ndarray) -> np.ndarray:
    """(N,) light at points p (3, N) with normals n: ambient, fill, and their room's lamp."""
    to_lamp = scene.lamp[:, room] - p  # (3, N)
    dist2 = np.einsum("in,in->n", to_lamp, to_lamp)  # (N,)
    cos = np.maximum(np.einsum("in,in->n", to_lamp, n) / np.sqrt(np.maximum(dist2, 1e-6)), 0)
    lamp = (LAMP * scene.lamp_power[room]) * cos / (1 + LAMP_FALLOFF * dist2)
    return AMBIENT + FILL * np.maximum(FILL_DIR @ n, 0) + BOUNCE * np.maximum(-n[2], 0) + lamp


def faced_room(scene: SceneArrays, p: np.ndarray, d: np.ndarray, length: np.ndarray) -> np.ndarray:
    """(N,) room index + 1 of the room each hit p (3, N) faces: the point nudged back along d."""
    back = NUDGE / length  # (N,) z-depth units per NUDGE metres
    return room_lookup(scene, p[0] - back * d[0], p[1] - back * d[1], p[2] - back * d[2])


def shade(scene: SceneArrays, p: np.ndarray, d: np.ndarray, t: np.ndarray, k: np.ndarray,
          room: np.ndarray) -> np.ndarray:
    """Linear colours (3, N) of hits p (3, N) at z-depth t (N,) along d on primitives k, facing room."""
    n, u, v = surface_frame(scene, k, p, d)  # n is unit already
    m = scene.material(k, room)  # (N,)
    factor, white = apply_textures(scene.mat_texture[m], u, v)
    light = lighting(scene, p, n, room) / (1 + HAZE * t)  # (N,)
    return (scene.mat_color[:, m] * factor + white) * light
