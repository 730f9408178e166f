"""PNG pictures of a procedural world for the page: a storey's floor plan and a viewpoint's panorama."""

from __future__ import annotations

import io

from PIL import Image

from vlnkit.errors import UnknownViewpointError
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.render import Camera, render_panorama
from vlnkit.viewer.payload import PLAN_SCALE, plan_box
from vlnkit.worlds.pictures import _HEADER, plan_picture


def png_bytes(image: Image.Image) -> bytes:
    """The PNG encoding of a picture."""
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def plan_png(house: House, storey: int) -> bytes:
    """The floor plan of one storey without paths, title or legend (the page draws those)."""
    picture = plan_picture(house, storey=storey, scale=PLAN_SCALE)
    width, height = plan_box(house)
    return png_bytes(picture.crop((0, _HEADER, width, _HEADER + height)))


def panorama_png(house: House, viewpoint: str, width: int, height: int) -> bytes:
    """The 12 level views from a viewpoint, tiled left to right from heading 0 (north) clockwise.

    Column ``u`` of the strip looks at heading ``(u / W) * 360 - 15`` degrees (each view keeps its
    central 30 degrees).
    """
    vp = next((v for v in house.viewpoints if v.viewpoint_id == viewpoint), None)
    if vp is None:
        raise UnknownViewpointError(f"viewpoint {viewpoint!r:.60} is not in scan {house.scan!r}")
    frame = render_panorama(house, (vp.x, vp.y, vp.z), Camera(width, height, vfov=60))
    return png_bytes(Image.fromarray(frame.rgb))
