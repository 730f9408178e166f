"""Render-only geometry derived from door records: casings, and arches for arched styles.

A door's opening is already cut from its wall. Every door gets a casing (two jambs and a head
piece standing a few centimetres proud of both wall faces, outside the opening, so walking is
unaffected). A styled door (``Door.style`` other than ``"plain"``) gets a casing in the colour
and pattern its words name - ``"red arched"``, ``"striped"``, ``"blue checkered"`` - and, when
arched, stepped spandrels that round off the top of the opening (above head height).
"""

from __future__ import annotations

import math

from vlnkit.scenes.procedural.house import DOOR_HEIGHT, STOREY_HEIGHT, Door, House

Box = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float], str]

COLOR_WORDS = {
    "red": (0.75, 0.06, 0.05), "blue": (0.06, 0.18, 0.75), "green": (0.08, 0.55, 0.12),
    "yellow": (0.95, 0.78, 0.05), "orange": (0.95, 0.4, 0.03), "purple": (0.45, 0.1, 0.6),
    "pink": (0.95, 0.4, 0.6), "black": (0.03, 0.03, 0.03), "white": (0.95, 0.95, 0.95),
    "brown": (0.4, 0.2, 0.08), "gray": (0.45, 0.45, 0.45), "grey": (0.45, 0.45, 0.45),
}  # fmt: skip
PATTERN_WORDS = {"striped": "diagonal", "stripes": "diagonal", "checkered": "checker", "checker": "checker",
                 "wooden": "wood", "wood": "wood", "marble": "marble", "tiled": "tile", "panelled": "tile",
                 "paneled": "tile"}
ARCH_WORDS = {"arched", "arch", "round", "rounded"}  # "round-top" splits into "round", "top"
PLAIN_CASING = ((0.93, 0.92, 0.88), "plain")
STYLED_DEFAULT = (0.06, 0.06, 0.07)  # a styled door whose words name no colour: black
CASING = 0.07  # metres: width of a plain door's jambs and head piece
STYLED_CASING = 0.16  # a styled door's wider, coloured frame
PROUD = 0.025  # metres the casing stands out of each wall face
ARCH_STEPS = 5


def door_look(style: str) -> tuple[tuple[float, float, float], str, bool]:
    """Casing colour, texture name and whether the opening is arched, from a style string."""
    words = style.lower().replace("-", " ").split()
    if not words or words == ["plain"]:
        return (*PLAIN_CASING, False)
    color = next((COLOR_WORDS[w] for w in words if w in COLOR_WORDS), STYLED_DEFAULT)
    texture = next((PATTERN_WORDS[w] for w in words if w in PATTERN_WORDS), "plain")
    return color, texture, bool(ARCH_WORDS.intersection(words))


def wall_span(house: House, door: Door) -> tuple[float, float]:
    """The wall's extent across its thickness at a door (from the lintel or a wall piece)."""
    across = 1 if door.axis == "x" else 0  # axis "x": the wall runs along x, thickness along y
    point = (door.x, door.y)
    best = None
    for s in house.solids:
        lo, hi = (s.x0, s.y0), (s.x1, s.y1)
        if lo[across] - 1e-6 <= point[across] <= hi[across] + 1e-6 and s.kind in ("lintel", "wall"):
            along = 1 - across
            gap = max(lo[along] - point[along], point[along] - hi[along], 0.0)
            if gap <= door.width / 2 + 0.05 and (best is None or s.kind == "lintel"):
                best = (lo[across], hi[across])
    return best if best is not None else (point[across] - 0.06, point[across] + 0.06)


Corners = tuple[tuple[float, float, float], tuple[float, float, float]]


def _oriented(door: Door, a0: float, a1: float, c0: float, c1: float, z0: float, z1: float) -> Corners:
    """A box given along-wall (a) and across-wall (c) extents, in world (lo, hi) corners."""
    if door.axis == "x":
        return (a0, c0, z0), (a1, c1, z1)
    return (c0, a0, z0), (c1, a1, z1)


def door_boxes(house: House, door: Door) -> list[Box]:
    """Casing (and arch) boxes of one door."""
    color, texture, arched = door_look(door.style)
    c0, c1 = wall_span(house, door)
    c0, c1 = c0 - PROUD, c1 + PROUD
    w = CASING if door.style.strip().lower() in ("", "plain") else STYLED_CASING
    mid = door.x if door.axis == "x" else door.y
    left, right = mid - door.width / 2, mid + door.width / 2
    floor, top = door.storey * STOREY_HEIGHT, door.storey * STOREY_HEIGHT + DOOR_HEIGHT
    pieces = [(left - w, left, floor, top + w), (right, right + w, floor, top + w),
              (left - w, right + w, top, top + w)]
    if arched:
        radius = door.width / 2
        for i in range(ARCH_STEPS):  # band i spans z in [zc + R i/n, zc + R (i+1)/n]
            z_lo = top - radius + radius * i / ARCH_STEPS
            half = math.sqrt(max(radius**2 - (z_lo + radius / (2 * ARCH_STEPS) - top + radius) ** 2, 0.0))
            pieces += [(left, mid - half, z_lo, top), (mid + half, right, z_lo, top)]
    corners = [_oriented(door, a0, a1, c0, c1, z0, z1) for a0, a1, z0, z1 in pieces]
    return [(lo, hi, color, texture) for lo, hi in corners]
