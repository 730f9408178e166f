"""Render every viewpoint's 36 views once; encode them (EfficientNet-Lite0) and box the objects."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from vlnkit.pretrained import efficientnet_lite0, imagenet_input
from vlnkit.scenes.procedural.coords import storey_of
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, House, Viewpoint
from vlnkit.scenes.procedural.render import Camera, Frame, object_boxes, render_views

FEATURE_NAME = "efficientnet_lite0"
FEATURE_DIM = 1280


class ViewEncoder:
    """ImageNet EfficientNet-Lite0 (weights shipped in a PyPI wheel): images -> 1280-d features."""

    def __init__(self) -> None:
        self.model = efficientnet_lite0("EfficientNet-Lite0 view features "
                                        "(build the world with --no-features to skip them)")

    @torch.inference_mode()
    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N, H, W, 3) uint8 images -> (N, 1280) float32 globally pooled features."""
        fmap = self.model.extract_features(imagenet_input(np.stack(images)))  # (N, 1280, h, w)
        return fmap.mean(dim=(2, 3)).numpy().astype(np.float32)  # (N, 1280)


def viewpoint_frames(house: House, viewpoint: Viewpoint, camera: Camera, shading: bool = True) -> list[Frame]:
    """The 36 discretized views (12 headings x 3 elevations) from a viewpoint's camera.

    ``shading=False`` leaves RGB black (several times faster) when only boxes are wanted.
    """
    storey = storey_of(viewpoint.z, CAMERA_HEIGHT)
    return render_views(house, (viewpoint.x, viewpoint.y, viewpoint.z), camera=camera, storey=storey,
                        shading=shading)


def bbox_record(
    frames: Sequence[Frame], house: House, viewpoint: Viewpoint, bbox_size: tuple[int, int]
) -> dict[str, Any]:
    """REVERIE BBox content ``{vp: {objId: {name, visible_pos, bbox2d}}}`` from the 36 frames."""
    names = {o.object_id: o.name for o in house.objects}
    seen: dict[int, dict[str, Any]] = {}
    for ix, frame in enumerate(frames):
        for obj_id, box in sorted(object_boxes(frame, house, min_area=4, image_size=bbox_size).items()):
            entry = seen.setdefault(obj_id, {"name": names[obj_id], "visible_pos": [], "bbox2d": []})
            entry["visible_pos"].append(ix)
            entry["bbox2d"].append([int(v) for v in box])
    return {viewpoint.viewpoint_id: {str(k): seen[k] for k in sorted(seen)}}
