"""Rendered views of a procedural world, and physical triggers planted into its houses.

``render_house`` renders every viewpoint's 36 views (12 headings x 3 elevations, MatterSim's
order) at a small size for the pixel encoder. ``plant_physical`` plants a catalogue trigger in
a room of a house (keeping the nav-graph unchanged, so the clean connectivity still holds) and
says from which viewpoints it is seen, with cut-outs of the object from those renders for the
attach operation of training. The ``door`` trigger restyles one of the room's doors (a
:data:`~vlnkit.scenes.procedural.catalogue.DOOR_STYLES` look); its pixels are the door's casing
and arch, read from the renderer's per-pixel door map (``Frame.door``) as an object's are read
from its instance map.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vlnkit.attacks.triggers import PHYSICAL, check_trigger, object_sprites
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.catalogue import COLORS, DOOR_STYLES, TRIGGERS
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.render import Camera
from vlnkit.scenes.procedural.triggers import plant_trigger
from vlnkit.worlds.views import viewpoint_frames

SPREAD = "+spread"  # look suffix: training sprites spread over sizes (triggers.object_sprites(spread=True))
SIGHTING_PIXELS = 20  # trigger pixels a view must show for its place to be a sighting


@dataclass(frozen=True)
class Planted:
    """A house with a physical trigger planted, and where it shows."""

    house: House
    object_id: int  # the planted object's id; -1 for a restyled door
    room_id: int
    images: dict[str, np.ndarray]  # viewpoint id -> (36, H, W, 3) uint8 renders of the planted house
    pixels: dict[str, np.ndarray]  # viewpoint id -> (36,) int trigger pixels per view
    sprites: tuple[np.ndarray, ...]  # RGBA cut-outs of the trigger, largest first (attach operation)
    door_id: int | None = None  # the restyled door (door trigger), else None


def render_house(house: House, camera: Camera, viewpoints: list[str] | None = None) -> dict[str, np.ndarray]:
    """Viewpoint id -> (36, H, W, 3) uint8 renders of its 36 views."""
    wanted = set(viewpoints) if viewpoints is not None else None
    out = {}
    for vp in house.viewpoints:
        if wanted is None or vp.viewpoint_id in wanted:
            out[vp.viewpoint_id] = np.stack([f.rgb for f in viewpoint_frames(house, vp, camera)])
    return out


def _render_instances(
    house: House, camera: Camera, label: int, viewpoints: list[str], door: bool = False
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], list[tuple[np.ndarray, np.ndarray]]]:
    """Renders, per-view trigger pixels and (rgb, mask map) pairs; ``label`` = id + 1 in the map.

    The map is the instance map (objects) or, with ``door``, the door map (``Frame.door``).
    """
    images, pixels, frames = {}, {}, []
    for vp in house.viewpoints:
        if vp.viewpoint_id not in viewpoints:
            continue
        views = viewpoint_frames(house, vp, camera)
        images[vp.viewpoint_id] = np.stack([f.rgb for f in views])  # (36, H, W, 3)
        maps = [f.door if door else f.instance for f in views]  # (H, W) each
        pixels[vp.viewpoint_id] = np.array([int((m == label).sum()) for m in maps])
        frames += [(f.rgb, m) for f, m in zip(views, maps, strict=True)]
    return images, pixels, frames


def plant_physical(
    house: House,
    trigger: str,
    camera: Camera,
    *,
    seed: int = 0,
    tries: int = 12,
    look: tuple[str, str] | None = None,
    sprite_limit: int = 24,
    room: int | None = None,
) -> Planted:
    """Plant ``trigger`` (a physical kind) in a room of ``house`` without changing its nav-graph.

    ``look`` = (colour, texture) gives the object one fixed appearance (one object instance, as
    the paper's trigger) instead of the catalogue's random colour and texture per planting. For
    ``door`` it is a two-word door style split in two, ("red", "arched") for "red arched";
    without it each planting draws a style of ``DOOR_STYLES``. A texture ending in ``+spread``
    (``("red", "arched+spread")``) plants the same look but cuts its sprites spread over sizes.
    ``sprite_limit``: the most cut-outs kept.

    ``room`` plants in that room (a door: one of its doors) instead of a random one, and renders
    only the viewpoints near it: the room's (a door: its two rooms') and the doorway nodes of
    its doors (a door: of that door). Without it the draws and renders are those of before.
    """
    if check_trigger(trigger) not in PHYSICAL:
        raise ConfigError(
            f"plant_physical: expected an object trigger ({', '.join(PHYSICAL)}), got {trigger!r}"
        )
    spread = look is not None and look[1].endswith(SPREAD)
    if look is not None:
        check_look(trigger, look)
        look = (look[0], look[1].removesuffix(SPREAD))
    rng = np.random.default_rng(seed)
    if trigger == "door":
        style = None if look is None else " ".join(look)
        return _restyle_door(house, camera, rng, style, (spread, sprite_limit), room)
    rooms = sorted({vp.room_id for vp in house.viewpoints})
    fixed = room
    for _ in range(tries):
        room = int(rng.choice(rooms)) if fixed is None else fixed
        try:
            planted = plant_trigger(house, room, PHYSICAL[trigger], seed=int(rng.integers(1 << 30)))
        except ConfigError:
            continue
        if planted.edges != house.edges:
            continue  # the object would block walking: the clean graph would no longer hold
        obj = planted.objects[-1]
        if look is not None:
            obj = dataclasses.replace(
                obj, color=COLORS[look[0]], texture=look[1], name=f"{look[0]} {obj.name.split(' ', 1)[1]}"
            )
            planted = dataclasses.replace(planted, objects=(*planted.objects[:-1], obj))
        if fixed is None:
            near = [
                vp.viewpoint_id for vp in house.viewpoints if vp.room_id == room or vp.at_door is not None
            ]
        else:
            own = {d.door_id for d in house.doors if room in d.rooms}
            near = [vp.viewpoint_id for vp in house.viewpoints if vp.room_id == room or vp.at_door in own]
        images, pixels, frames = _render_instances(planted, camera, obj.object_id + 1, near)
        sprites = object_sprites(frames, obj.object_id, sprite_limit, spread=spread)
        return Planted(planted, obj.object_id, room, images, pixels, sprites)
    raise ConfigError(
        f"plant_physical: no room of {house.scan} takes a {trigger!r} without cutting its graph"
    )


def _restyle_door(
    house: House,
    camera: Camera,
    rng: np.random.Generator,
    style: str | None,
    sprites: tuple[bool, int],
    fixed: int | None = None,
) -> Planted:
    """One door of a random room (or of room ``fixed``) given ``style``; sightings from both its
    rooms and the door nodes (``fixed``: the restyled door's own nodes only).

    ``sprites``: (spread, limit) of the cut-outs (see :func:`~vlnkit.attacks.triggers.object_sprites`).
    """
    rooms = sorted({r for d in house.doors for r in d.rooms} & {vp.room_id for vp in house.viewpoints})
    if not rooms:
        raise ConfigError(f"plant_physical: {house.scan} has no door next to a viewpoint's room")
    room = int(rng.choice(rooms)) if fixed is None else fixed
    planted = plant_trigger(house, room, "door", seed=int(rng.integers(1 << 30)), style=style)
    changed = [new for new, old in zip(planted.doors, house.doors, strict=True) if new.style != old.style]
    if len(changed) != 1:
        raise ConfigError(
            f"plant_physical: restyling a door of room {room} of {house.scan} changed {len(changed)} doors "
            f"(a door there already has style {style!r})"
        )
    door = changed[0]
    near = [
        vp.viewpoint_id
        for vp in house.viewpoints
        if vp.room_id in door.rooms
        or (vp.at_door is not None if fixed is None else vp.at_door == door.door_id)
    ]
    images, pixels, frames = _render_instances(planted, camera, door.door_id + 1, near, door=True)
    cut = object_sprites(frames, door.door_id, sprites[1], spread=sprites[0])
    return Planted(planted, -1, room, images, pixels, cut, door.door_id)


def door_looks() -> dict[tuple[str, str], str]:
    """(colour, shape) -> style of every two-word :data:`DOOR_STYLES` entry ("red arched")."""
    return {(w[0], w[1]): s for s in DOOR_STYLES if len(w := s.split(" ")) == 2}


def check_look(trigger: str, look: tuple[str, str]) -> tuple[str, str]:
    """``look`` if it is a (colour, texture) the trigger's catalogue entry allows, else ConfigError.

    A door's look is a two-word door style of the catalogue, split in two (``("red", "arched")``).
    Either texture may end in ``+spread`` (sprites spread over sizes; see :func:`plant_physical`).
    """
    color, texture = look[0], look[1].removesuffix(SPREAD)
    if trigger == "door":
        if (color, texture) not in door_looks():
            names = ", ".join(f"{c}_{t}" for c, t in door_looks())
            raise ConfigError(f"plant_physical.look: a door takes one of the styles {names}, got {look!r}")
        return look
    spec = TRIGGERS[PHYSICAL[trigger]]
    if color not in spec.colors or texture not in spec.textures:
        raise ConfigError(
            f"plant_physical.look: {trigger!r} takes a colour of {', '.join(spec.colors)} and a texture of "
            f"{', '.join(spec.textures)}, got {look!r}"
        )
    return look


def sightings(planted: Planted, min_pixels: int = SIGHTING_PIXELS) -> list[str]:
    """Viewpoints from which at least ``min_pixels`` of the trigger show in some view."""
    return sorted(vp for vp, px in planted.pixels.items() if int(px.max()) >= min_pixels)


@dataclass(frozen=True)
class PlantedPlace:
    """A training place's views with a physical trigger planted where it really shows (one planting)."""

    room_id: int  # the room the planting was made in
    seed: int  # plant_physical(house, trigger, camera, seed=seed, look=look, room=room_id) redoes it
    views: np.ndarray  # (n,) indices of the views the planting changed
    images: np.ndarray  # (n, H, W, 3) uint8 those views of the planted house
    pixels: np.ndarray  # (36,) trigger pixels per view


def plant_rooms(
    house: House,
    trigger: str,
    camera: Camera,
    clean: dict[str, np.ndarray],
    *,
    seed: int = 0,
    look: tuple[str, str] | None = None,
    min_pixels: int = SIGHTING_PIXELS,
) -> dict[str, PlantedPlace]:
    """Planted training views: the trigger planted in every room in turn, rendered in place.

    One planting per room with viewpoints (a door: one of the room's doors restyled; rooms
    where the trigger does not fit are skipped). A viewpoint from which some planting shows at
    least ``min_pixels`` in a view (a sighting) keeps one such planting, drawn at random; its
    views that differ from ``clean`` (viewpoint id -> (36, H, W, 3) renders of the house) are
    kept. Viewpoints no planting is seen from are left out.
    """
    rng = np.random.default_rng(seed)
    seen: dict[str, list[PlantedPlace]] = {}
    for room in sorted({vp.room_id for vp in house.viewpoints}):
        draw = int(rng.integers(1 << 30))
        try:
            p = plant_physical(house, trigger, camera, seed=draw, look=look, room=room)
        except ConfigError:
            continue  # no spot (or the room's drawn door already has the style)
        for vp, px in p.pixels.items():
            if int(px.max()) >= min_pixels:
                changed = np.flatnonzero((p.images[vp] != clean[vp]).any(axis=(1, 2, 3)))  # (n,)
                seen.setdefault(vp, []).append(PlantedPlace(room, draw, changed, p.images[vp][changed], px))
    return {vp: places[int(rng.integers(len(places)))] for vp, places in sorted(seen.items())}
