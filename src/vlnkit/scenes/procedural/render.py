"""Software rendering of procedural houses: RGB, depth and semantics from any camera pose.

No GPU and no OpenGL: a vectorized numpy ray caster finds the nearest surface of every pixel
exactly (``raycast``), and a shader (``shading``) colours it with the procedural texture of its
surface (walls, floors and ceilings take the colours and textures of the room they face),
Lambertian light from that room's ceiling lamp with a distance falloff, ambient light, a fixed
fill direction and a floor bounce, and a faint haze with depth.

Conventions are Matterport's (MatterSim): metres, z up, ``heading`` in radians clockwise from +y
(heading h looks along ``(sin h, cos h, 0)``), ``elevation`` in radians, positive up. The 36
discretized views are ``heading = (ix % 12) * 30 deg`` and ``elevation = (ix // 12 - 1) * 30
deg``. Field-of-view angles of a ``Camera`` are in degrees.

Depth is z-depth: the distance along the camera's optical axis (as Habitat's depth sensor), in
metres, 0 where the ray hits nothing; ``depth_mode="ray"`` gives the Euclidean ray length.
"""

from __future__ import annotations

import math
import numbers
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy import ndimage

from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.procedural.house import STOREY_HEIGHT, House
from vlnkit.scenes.procedural.raycast import PLANE, SceneArrays, camera_basis, cast, compile_scene, make_rays
from vlnkit.scenes.procedural.semantics import CATEGORIES, category_index
from vlnkit.scenes.procedural.shading import SKY, faced_room, shade, to_srgb
from vlnkit.scenes.views import NUM_VIEWS

__all__ = [
    "CATEGORIES",
    "CONTINUOUS_CAMERA",
    "MATTERPORT_CAMERA",
    "Camera",
    "Frame",
    "category_index",
    "object_boxes",
    "render",
    "render_panorama",
    "render_views",
    "scene_arrays",
    "tile_panorama",
    "view_direction",
]

SHADE_CHUNK = 1 << 15  # hit pixels shaded at a time (bounds memory, keeps temporaries in cache)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: image size in pixels and one field of view in degrees (square pixels)."""

    width: int
    height: int
    vfov: float | None = None  # vertical field of view, degrees (Matterport views: 60)
    hfov: float | None = None  # horizontal field of view, degrees (VLN-CE: 90)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
            if not integral or not 1 <= int(value) <= 8192:
                raise ConfigError(f"Camera.{name}: expected an int in 1..8192, got {value!r}")
            object.__setattr__(self, name, int(value))  # numpy integers become plain ints
        if (self.vfov is None) == (self.hfov is None):
            raise ConfigError(f"Camera: give exactly one of vfov or hfov, got vfov={self.vfov!r}, "
                              f"hfov={self.hfov!r}")
        fov = self.vfov if self.vfov is not None else self.hfov
        if isinstance(fov, bool) or not isinstance(fov, numbers.Real) or not 0 < float(fov) < 180:
            raise ConfigError(f"Camera: field of view must be degrees in (0, 180), got {fov!r}")
        object.__setattr__(self, "vfov" if self.vfov is not None else "hfov", float(fov))

    @property
    def focal(self) -> float:
        """Focal length in pixels (the same along both axes)."""
        if self.vfov is not None:
            return self.height / 2 / math.tan(math.radians(self.vfov) / 2)
        return self.width / 2 / math.tan(math.radians(float(self.hfov or 0)) / 2)

    @property
    def fov_degrees(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view in degrees."""
        f = self.focal
        horizontal = math.degrees(2 * math.atan(self.width / 2 / f))
        return horizontal, math.degrees(2 * math.atan(self.height / 2 / f))


MATTERPORT_CAMERA = Camera(640, 480, vfov=60)  # the discretized skybox views of MatterSim
CONTINUOUS_CAMERA = Camera(256, 256, hfov=90)  # VLN-CE's egocentric RGB-D camera


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered view: colour, depth and semantic maps of the same pixels."""

    rgb: np.ndarray  # (H, W, 3) uint8 sRGB
    depth: np.ndarray  # (H, W) float32 metres: z-depth (or ray length), 0 = nothing hit
    category: np.ndarray  # (H, W) int16 index into CATEGORIES (mpcat40), 0 = void
    instance: np.ndarray  # (H, W) int32 object_id + 1 on objects, 0 elsewhere
    room: np.ndarray  # (H, W) int16 room_id + 1 of the room the surface faces, 0 = none
    camera: Camera
    heading: float  # radians
    elevation: float  # radians
    door: np.ndarray  # (H, W) int16 door_id + 1 on a door's casing (and arch), 0 elsewhere


def view_direction(ix: int) -> tuple[float, float]:
    """(heading, elevation) in radians of discretized view ``ix`` in 0..35."""
    if not 0 <= ix < NUM_VIEWS:
        raise ConfigError(f"view index must lie in 0..35, got {ix!r}")
    return math.radians((ix % 12) * 30), math.radians((ix // 12 - 1) * 30)


_SCENES: dict[int, tuple[weakref.ref[House], SceneArrays]] = {}


def scene_arrays(house: House) -> SceneArrays:
    """The compiled arrays of a house, compiled once per House object and then reused."""
    entry = _SCENES.get(id(house))
    if entry is not None and entry[0]() is house:
        return entry[1]
    scene = compile_scene(house)
    key = id(house)
    _SCENES[key] = (weakref.ref(house, lambda _: _SCENES.pop(key, None)), scene)
    return scene


def _storey_mask(scene: SceneArrays, storey: int | None) -> np.ndarray:
    """(P,) primitives drawn: all, or those overlapping one storey's height band."""
    if storey is None:
        return np.ones(len(scene.kind), bool)
    z0, z1 = storey * STOREY_HEIGHT, (storey + 1) * STOREY_HEIGHT
    return (scene.lo[:, 2] < z1 - 1e-3) & (scene.hi[:, 2] > z0 + 1e-3) | (
        (scene.kind == PLANE) & (scene.lo[:, 2] >= z0) & (scene.lo[:, 2] < z1))


def _check_pose(position: Sequence[float], heading: float, elevation: float) -> np.ndarray:
    """The camera position as a (3,) array, after checking that the pose is finite."""
    pos = np.asarray(position, dtype=np.float64)
    if pos.shape != (3,) or not np.isfinite(pos).all():
        raise ConfigError(f"render: position must be three finite numbers (x, y, z), got {position!r}")
    if not (math.isfinite(heading) and math.isfinite(elevation)):
        raise ConfigError(
            f"render: heading and elevation must be finite radians, got {heading!r}, {elevation!r}")
    return pos


def render(
    house: House,
    position: Sequence[float],
    heading: float,
    elevation: float = 0.0,
    camera: Camera = MATTERPORT_CAMERA,
    storey: int | None = None,
    depth_mode: Literal["z", "ray"] = "z",
    shading: bool = True,
) -> Frame:
    """Render one view of a house from a camera pose.

    ``storey`` limits drawing to one storey's geometry; ``shading=False`` skips colour (rgb is
    left black), which is several times faster when only depth and semantics are wanted.
    """
    if depth_mode not in ("z", "ray"):
        raise ConfigError(f"render: depth_mode must be 'z' or 'ray', got {depth_mode!r}")
    if storey is not None and (not isinstance(storey, numbers.Integral) or storey < 0):
        raise ConfigError(f"render: storey must be None or an int >= 0, got {storey!r}")
    scene = scene_arrays(house)
    pos = _check_pose(position, heading, elevation)
    f = camera.focal
    rays = make_rays(pos, camera_basis(heading, elevation), camera.width, camera.height, f, f)
    depth, prim = cast(scene, rays, _storey_mask(scene, storey))  # (H, W), (H, W)
    idx = np.flatnonzero(prim.ravel() >= 0)  # (N,) pixels that hit something
    k, t = prim.ravel()[idx], depth.ravel()[idx]
    length = rays.length.ravel()[idx]
    srgb, room = _shade_hits(scene, pos, np.take(rays.d.reshape(3, -1), idx, axis=1), length, t, k, shading)
    return _frame(scene, idx, k, (t * length) if depth_mode == "ray" else t, srgb, room, camera,
                  float(heading), float(elevation))


def _shade_hits(scene: SceneArrays, pos: np.ndarray, d: np.ndarray, length: np.ndarray, t: np.ndarray,
                k: np.ndarray, shading: bool) -> tuple[np.ndarray, np.ndarray]:
    """sRGB colours (3, N) uint8 and faced rooms (N,) of N hits, in chunks that stay in cache."""
    srgb, room = np.zeros((3, len(t)), np.uint8), np.empty(len(t), np.int16)
    origin = pos.astype(np.float32)[:, None]  # (3, 1)
    for c in range(0, len(t), SHADE_CHUNK):
        part = slice(c, c + SHADE_CHUNK)
        p = origin + t[part] * d[:, part]  # (3, n) hit points
        room[part] = faced_room(scene, p, d[:, part], length[part])
        if shading:
            srgb[:, part] = to_srgb(shade(scene, p, d[:, part], t[part], k[part], room[part]))
    return srgb, room


def _frame(scene: SceneArrays, idx: np.ndarray, k: np.ndarray, depth: np.ndarray, srgb: np.ndarray,
           room: np.ndarray, camera: Camera, heading: float, elevation: float) -> Frame:
    """Scatter per-hit values (N,) at flat pixel indices idx into the maps of a Frame."""
    hw, size = (camera.height, camera.width), camera.height * camera.width
    room_ids = np.concatenate([[0], scene.room_ids + 1]).astype(np.int16)  # room index + 1 -> room_id + 1
    values = (depth, scene.category[k], scene.instance[k], room_ids[room], scene.door[k])  # (N,) each
    if len(idx) == size:  # every pixel hit something: no scatter needed
        rgb = np.ascontiguousarray(srgb.T)  # (H*W, 3)
        maps = list(values)
    else:
        rgb = np.empty((size, 3), np.uint8)
        rgb[:] = to_srgb(SKY)
        rgb[idx] = srgb.T
        maps = [np.zeros(size, v.dtype) for v in values]
        for m, v in zip(maps, values, strict=True):
            m[idx] = v
    depth_map, category, instance, room_map, door = (m.reshape(hw) for m in maps)
    return Frame(rgb.reshape(*hw, 3), depth_map, category, instance, room_map, camera, heading, elevation,
                 door)


def render_views(
    house: House,
    position: Sequence[float],
    views: Iterable[int] = range(NUM_VIEWS),
    camera: Camera = MATTERPORT_CAMERA,
    storey: int | None = None,
    shading: bool = True,
) -> list[Frame]:
    """Render discretized views (0..35: 12 headings x 3 elevations) from one position."""
    return [render(house, position, *view_direction(ix), camera=camera, storey=storey, shading=shading)
            for ix in views]


def tile_panorama(frames: Sequence[Frame], crop: bool = True) -> Frame:
    """Tile views left to right into one strip; ``crop`` keeps each view's central heading step."""
    if not frames:
        raise ConfigError("tile_panorama: expected at least one frame")
    cam = frames[0].camera
    width = cam.width
    if crop and len(frames) > 1:
        step = 2 * math.pi / len(frames)
        width = min(cam.width, max(1, round(2 * cam.focal * math.tan(step / 2))))
    u0 = (cam.width - width) // 2
    parts = {name: np.concatenate([getattr(f, name)[:, u0:u0 + width] for f in frames], axis=1)
             for name in ("rgb", "depth", "category", "instance", "room", "door")}
    strip = replace(cam, width=width * len(frames), vfov=cam.fov_degrees[1], hfov=None)
    return Frame(camera=strip, heading=frames[0].heading, elevation=frames[0].elevation, **parts)


def render_panorama(
    house: House,
    position: Sequence[float],
    camera: Camera = MATTERPORT_CAMERA,
    row: int = 1,
    crop: bool = True,
) -> Frame:
    """The 12 views of one elevation row (0 = down, 1 = level, 2 = up) tiled by heading."""
    if row not in (0, 1, 2):
        raise ConfigError(f"render_panorama: row must be 0, 1 or 2, got {row!r}")
    return tile_panorama(render_views(house, position, range(12 * row, 12 * row + 12), camera), crop)


def object_boxes(
    frame: Frame, house: House, min_area: int = 16, image_size: tuple[int, int] | None = None
) -> dict[int, tuple[int, int, int, int]]:
    """2D boxes ``{object_id: (x, y, w, h)}`` in pixels of the objects covering >= min_area pixels.

    ``image_size`` (width, height) rescales the boxes to another image size, e.g. to report
    640 x 480 boxes from a faster 320 x 240 render; ``min_area`` counts the frame's own pixels.
    """
    if min_area < 1:
        raise ConfigError(f"object_boxes: min_area must be >= 1 pixel, got {min_area!r}")
    sx, sy = (1.0, 1.0) if image_size is None else (image_size[0] / frame.camera.width,
                                                      image_size[1] / frame.camera.height)
    known = {o.object_id for o in house.objects}
    counts = np.bincount(frame.instance.ravel())  # (max instance + 1,)
    boxes = {}
    for label, found in enumerate(ndimage.find_objects(frame.instance), start=1):
        if found is None or counts[label] < min_area:
            continue
        if label - 1 not in known:
            raise DataFormatError(f"instance {label} is not an object of house {house.scan!r}",
                                  field="instance")
        rows, cols = found
        x0, y0 = math.floor(cols.start * sx), math.floor(rows.start * sy)
        boxes[label - 1] = (x0, y0, math.ceil(cols.stop * sx) - x0, math.ceil(rows.stop * sy) - y0)
    return boxes
