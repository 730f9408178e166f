"""A learned waypoint predictor: a heatmap over 120 angles x 12 distances from the 12-view depth panorama.

After the candidate waypoint predictors of the paper's lineage (CWP, Hong et al. 2022; ETPNav):
each level depth view (64 x 64, pooled to 32 x 32) goes through one small shared CNN, the 12
view vectors are mixed by circular 1-D convolutions over the views (so a view sees its
neighbours), and each view predicts the 10 angles x 12 distances of its own 30 degrees. The
heatmap is trained against Gaussians around the ground-truth waypoints (the nav-graph
neighbours of the node the panorama was taken at, :mod:`.waypoint_training`); at inference its
peaks survive a non-maximum suppression (a peak is the maximum over ``nms_bins`` angle bins
either side and every distance) and a score threshold, at most ``max_count``.

Angle bin ``a`` is ``3 a`` degrees clockwise of ahead; distance bin ``r`` is ``0.25 (r + 1)`` m.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn
from torch.nn import functional as F

from vlnkit.agents.llm_navigator.waypoints import Waypoint
from vlnkit.config import ConfigBase, option
from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, write_json

ANGLES, DISTANCES, VIEWS = 120, 12, 12
PER_VIEW = ANGLES // VIEWS  # 10 angle bins per 30-degree view
WEIGHTS, CONFIG = "model.safetensors", "config.json"


@dataclass(frozen=True)
class WaypointNetConfig(ConfigBase):
    """The learned predictor's network, target heatmap and peak picking."""

    name: ClassVar[str] = "waypoint_net"
    channels: int = option(16, help="Channels of the per-view CNN's first layer (doubled once).")
    hidden: int = option(128, help="Width of a view's feature vector.")
    step: float = option(0.25, help="Metres per distance bin (12 bins: 0.25 .. 3 m).")
    max_range: float = option(5.0, help="Depth (metres) the input is scaled by and clipped at.")
    sigma_angle: float = option(2.0, help="Target Gaussian's width in angle bins (3 degrees each).")
    sigma_distance: float = option(1.0, help="Target Gaussian's width in distance bins.")
    nms_bins: int = option(5, help="A peak is the largest score within this many angle bins either side.")
    threshold: float = option(0.3, help="Peaks below this score are dropped.")

    def validate(self) -> None:
        self.check_positive("channels", "hidden", "nms_bins")
        self.check_above_zero("step", "max_range", "sigma_angle", "sigma_distance")
        if not 0.0 < self.threshold < 1.0:
            self.fail("threshold", "a score in (0, 1)", self.threshold)


def prepare_depth(depths: Sequence[np.ndarray], max_range: float) -> np.ndarray:
    """(12, 32, 32) float32 inputs in [0, 1] from 12 (64, 64) z-depth views (0 = nothing hit -> far)."""
    out = []
    for depth in depths:
        d = np.where(depth > 0, np.minimum(depth, max_range), max_range) / max_range  # (H, W)
        h, w = d.shape
        out.append(d.reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3)))  # (H/2, W/2)
    return np.stack(out).astype(np.float32)  # (12, H/2, W/2)


class WaypointNet(nn.Module):
    """Depth panorama (B, 12, 32, 32) -> heatmap logits (B, 120, 12)."""

    def __init__(self, config: WaypointNetConfig) -> None:
        super().__init__()
        self.config = config
        c, h = config.channels, config.hidden
        self.view = nn.Sequential(
            nn.Conv2d(1, c, 3, stride=2, padding=1),  # (B*12, c, 16, 16)
            nn.ReLU(),
            nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),  # (B*12, 2c, 8, 8)
            nn.ReLU(),
            nn.Conv2d(2 * c, 2 * c, 3, stride=2, padding=1),  # (B*12, 2c, 4, 4)
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(2 * c * 16, h),
            nn.ReLU(),
        )
        self.mix = nn.ModuleList([nn.Conv1d(h, h, 3, padding=1, padding_mode="circular") for _ in range(2)])
        self.head = nn.Linear(h, PER_VIEW * DISTANCES)

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        b, v, hh, ww = depth.shape  # (B, 12, 32, 32)
        x = self.view(depth.reshape(b * v, 1, hh, ww)).reshape(b, v, -1)  # (B, 12, hidden)
        y = x.transpose(1, 2)  # (B, hidden, 12)
        for conv in self.mix:
            y = y + F.relu(conv(y))  # (B, hidden, 12)
        logits = self.head(y.transpose(1, 2))  # (B, 12, 10 * 12)
        logits = logits.reshape(b, v * PER_VIEW, DISTANCES)  # (B, 120, 12): view k's bins from 30k - 15 deg
        return torch.roll(logits, shifts=-(PER_VIEW // 2), dims=1)  # (B, 120, 12), bin a at 3a degrees


def target_heatmap(points: Sequence[tuple[float, float]], config: WaypointNetConfig) -> np.ndarray:
    """(120, 12) max of Gaussians around each ground-truth ``(angle radians, + right; distance m)``."""
    a = np.arange(ANGLES, dtype=np.float64)[:, None]  # (120, 1)
    r = np.arange(DISTANCES, dtype=np.float64)[None, :]  # (1, 12)
    out = np.zeros((ANGLES, DISTANCES))
    for angle, dist in points:
        ca = (math.degrees(angle) / (360 / ANGLES)) % ANGLES
        da = np.minimum(np.abs(a - ca), ANGLES - np.abs(a - ca))  # (120, 1) circular
        cr = min(dist, config.step * DISTANCES) / config.step - 1
        g = np.exp(-(da**2) / (2 * config.sigma_angle**2) - (r - cr) ** 2 / (2 * config.sigma_distance**2))
        out = np.maximum(out, g)  # (120, 12)
    return out.astype(np.float32)


def peaks(heat: np.ndarray, config: WaypointNetConfig, max_count: int) -> list[tuple[int, int, float]]:
    """(angle bin, distance bin, score) of the heatmap's NMS peaks above the threshold, best first."""
    best = heat.max(axis=1)  # (120,) best score per angle
    k = config.nms_bins
    window = np.stack([np.roll(best, s) for s in range(-k, k + 1)])  # (2k+1, 120)
    keep = (best >= window.max(axis=0)) & (best >= config.threshold)  # (120,)
    order = [int(a) for a in np.argsort(-best, kind="stable") if keep[a]]
    out: list[tuple[int, int, float]] = []
    for a in order:
        if len(out) < max_count and all(min(abs(a - b), ANGLES - abs(a - b)) > k for b, _, _ in out):
            out.append((a, int(heat[a].argmax()), float(best[a])))
    return out


class LearnedWaypointPredictor:
    """A trained :class:`WaypointNet` with its config; ``predict`` has the geometric predictor's signature."""

    def __init__(self, model: WaypointNet) -> None:
        self.model = model.eval()
        self.config = model.config

    def heatmaps(self, panoramas: np.ndarray) -> np.ndarray:
        """(N, 120, 12) scores in [0, 1] for (N, 12, 32, 32) prepared panoramas."""
        with torch.no_grad():
            logits = self.model(torch.from_numpy(np.ascontiguousarray(panoramas)))  # (N, 120, 12)
        return torch.sigmoid(logits).numpy()

    def from_heatmap(self, heat: np.ndarray, max_count: int) -> list[Waypoint]:
        """Waypoints at a heatmap's peaks, sorted by angle (left to right)."""
        out = []
        for a, r, _ in peaks(heat, self.config, max_count):
            deg = a * 360 / ANGLES
            angle = math.radians(deg if deg < 180 else deg - 360)
            dist = self.config.step * (r + 1)
            out.append(Waypoint(angle, dist, round(deg / 30) % VIEWS, dist))
        return sorted(out, key=lambda w: w.angle)

    def predict(self, depths: Sequence[np.ndarray], max_count: int = 6) -> list[Waypoint]:
        """Waypoints from 12 level (64, 64) depth views (view k looks 30 k degrees right of ahead)."""
        if len(depths) != VIEWS:
            raise DataFormatError(f"expected {VIEWS} depth views, got {len(depths)}", field="depths")
        heat = self.heatmaps(prepare_depth(depths, self.config.max_range)[None])[0]  # (120, 12)
        return self.from_heatmap(heat, max_count)

    def save(self, folder: Path) -> None:
        """``folder/model.safetensors`` and ``folder/config.json``, each written then renamed into place."""
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{WEIGHTS}.tmp"
        save_file({k: v.contiguous() for k, v in self.model.state_dict().items()}, str(tmp))
        os.replace(tmp, folder / WEIGHTS)
        write_json(folder / CONFIG, self.config.to_dict(), indent=1)

    @classmethod
    def load(cls, folder: str | Path) -> LearnedWaypointPredictor:
        """The predictor saved in ``folder`` (a named error when a file is missing or does not fit)."""
        folder = Path(folder)
        for name in (CONFIG, WEIGHTS):
            if not (folder / name).is_file():
                raise DataFormatError(
                    f"no {name}: train one with `vlnkit llm train-waypoints --out {folder}`",
                    path=folder / name,
                )
        model = WaypointNet(WaypointNetConfig.from_dict(read_json(folder / CONFIG)))
        try:
            model.load_state_dict(load_file(str(folder / WEIGHTS)))
        except (RuntimeError, OSError) as exc:
            raise DataFormatError(f"weights do not fit the config: {exc}", path=folder / WEIGHTS) from exc
        return cls(model)
