"""Candidate waypoints from a 12-direction RGB-D panorama: a depth-based geometric predictor.

Each level view's depth is lifted to points; points between ``floor_clearance`` and the
agent's height are obstacles. Their horizontal range per azimuth (1-degree bins over the
full circle, views cropped to their central 30 degrees) is the free-space profile; an
angle-by-distance heatmap is 1 where a bin is free out to that distance. Non-maximum
suppression keeps the local maxima of the free range that lie ``nms_deg`` apart, as
the learned predictors' heatmap NMS does (ETPNav, Open-Nav), and each kept angle becomes a
waypoint ``(theta, d)`` with ``d`` short of the obstacle by ``margin``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from vlnkit.config import ConfigBase, option

BINS = 360  # 1-degree azimuth bins, bin 0 = straight ahead, clockwise (+ right)


@dataclass(frozen=True)
class WaypointConfig(ConfigBase):
    """Geometry of the depth-based waypoint predictor."""

    camera_height: float = option(1.5, help="Metres from the floor to the camera.")
    floor_clearance: float = option(0.15, help="Points lower than this are floor, not obstacles.")
    body_height: float = option(1.6, help="Points higher than this do not block the agent.")
    max_range: float = option(5.0, help="Free range where no obstacle is seen (metres).")
    min_range: float = option(1.0, help="A direction must be free this far to hold a waypoint.")
    margin: float = option(0.5, help="Waypoints stop this short of the obstacle (metres).")
    max_distance: float = option(3.0, help="Farthest waypoint (metres).")
    step: float = option(0.25, help="Waypoint distances are multiples of this (the forward step).")
    width_deg: int = option(7, help="Angular width (degrees) a direction must be free over (min filter).")
    nms_deg: int = option(30, help="Kept waypoints are at least this many degrees apart.")

    def validate(self) -> None:
        self.check_above_zero("camera_height", "max_range", "min_range", "max_distance", "step")
        self.check_positive("width_deg", "nms_deg")


@dataclass(frozen=True)
class Waypoint:
    """A candidate: relative heading (radians, + right), distance (metres), the view index that sees it."""

    angle: float
    distance: float
    view: int  # which of the 12 views (0 = ahead, clockwise by 30 degrees)
    free_range: float  # metres free along the angle


def range_profile(depths: Sequence[np.ndarray], hfov_deg: float, config: WaypointConfig) -> np.ndarray:
    """(360,) free horizontal range per 1-degree azimuth from 12 z-depth views 30 degrees apart."""
    out = np.full(BINS, config.max_range)
    for k, depth in enumerate(depths):
        h, w = depth.shape  # (H, W) metres, 0 = nothing hit
        f = w / 2 / math.tan(math.radians(hfov_deg) / 2)
        u = (np.arange(w) + 0.5 - w / 2) / f  # (W,) tan of the column's azimuth
        v = (np.arange(h) + 0.5 - h / 2) / f  # (H,) tan below the optical axis
        horiz = depth * np.sqrt(1 + u[None, :] ** 2)  # (H, W) horizontal distance
        height = config.camera_height - depth * v[:, None]  # (H, W) height of the point
        blocks = (depth > 0) & (height > config.floor_clearance) & (height < config.body_height)
        col = np.where(blocks, horiz, np.inf).min(axis=0)  # (W,) nearest obstacle per column
        az = np.round(np.degrees(np.arctan(u)) + 30 * k).astype(int) % BINS  # (W,)
        keep = np.abs(np.degrees(np.arctan(u))) <= 15.5  # the view's central 30 degrees
        np.minimum.at(out, az[keep], np.minimum(col[keep], config.max_range))
    return out


def heatmap(profile: np.ndarray, config: WaypointConfig) -> np.ndarray:
    """(360, D) 1 where an azimuth is free out to each distance (D bins of ``step`` metres)."""
    dist = np.arange(config.step, config.max_range + 1e-9, config.step)  # (D,)
    return (profile[:, None] >= dist[None, :]).astype(np.float32)


def predict_waypoints(
    depths: Sequence[np.ndarray], hfov_deg: float, config: WaypointConfig, max_count: int = 6
) -> list[Waypoint]:
    """Waypoints from 12 level depth views (view k looks 30 k degrees right of ahead)."""
    profile = range_profile(depths, hfov_deg, config)  # (360,)
    free = ndimage.minimum_filter1d(profile, config.width_deg, mode="wrap")  # (360,) wide enough
    score = heatmap(free, config).sum(axis=1)  # (360,) free distance bins per azimuth
    peak = ndimage.maximum_filter1d(score, config.nms_deg, mode="wrap")  # (360,)
    order = np.argsort(-score, kind="stable")
    kept: list[int] = []
    for a in order.tolist():
        if free[a] < config.min_range or score[a] < peak[a] or len(kept) >= max_count:
            continue
        if all(min(abs(a - b), BINS - abs(a - b)) >= config.nms_deg for b in kept):
            kept.append(a)
    out = []
    for a in kept:
        d = min(config.max_distance, free[a] - config.margin)
        d = max(config.step, math.floor(d / config.step) * config.step)
        angle = math.radians(a if a < 180 else a - 360)
        out.append(Waypoint(angle, d, round(a / 30) % 12, float(free[a])))
    return sorted(out, key=lambda w: w.angle)
