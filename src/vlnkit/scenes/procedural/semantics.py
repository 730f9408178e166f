"""Semantic categories of rendered pixels: the 42 Matterport mpcat40 labels, in their own order.

Category ids are mpcat40 indices (``mpcat40.tsv`` of the Matterport3D release), so a rendered
category map reads like Matterport's and REVERIE's: 0 = void (nothing hit), 1 = wall,
2 = floor, 4 = door, 16 = stairs, 17 = ceiling, and every object category in between.
"""

from __future__ import annotations

MPCAT40: tuple[str, ...] = (
    "void", "wall", "floor", "chair", "door", "table", "picture", "cabinet", "cushion", "window",
    "sofa", "bed", "curtain", "chest_of_drawers", "plant", "sink", "stairs", "ceiling", "toilet",
    "stool", "towel", "mirror", "tv_monitor", "shower", "column", "bathtub", "counter",
    "fireplace", "lighting", "beam", "railing", "shelving", "blinds", "gym_equipment", "seating",
    "board_panel", "furniture", "appliances", "clothes", "objects", "misc", "unlabeled",
)  # fmt: skip
CATEGORIES = MPCAT40  # the category list a Frame.category map indexes
_INDEX = {name: i for i, name in enumerate(MPCAT40)}
VOID, WALL, FLOOR, DOOR, STAIRS, CEILING = 0, 1, 2, 4, 16, 17
MISC = _INDEX["misc"]


def category_index(name: str) -> int:
    """mpcat40 index of a category name (``"tv monitor"`` = ``"tv_monitor"``); unknown -> misc."""
    return _INDEX.get(name.strip().lower().replace(" ", "_"), MISC)
