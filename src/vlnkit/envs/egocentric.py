"""Egocentric RGB-D observations in the continuous env: each agent's current view, rendered and encoded.

:class:`EgocentricObservation` is an observation builder for :class:`~vlnkit.envs.continuous.ContinuousEnv`.
For every agent it renders the view from its pose with the procedural renderer (VLN-CE's
camera: 90 deg HFOV, sensor 1.25 m above the floor) and encodes RGB with the offline ImageNet
EfficientNet-Lite0 (``extract_features``: a (1280, g, g) grid) and depth with a small CNN
pretrained by depth auto-encoding on the procedural world (:mod:`vlnkit.envs.depth_encoder`).

Rendering is the cost, so two approximations, both fields of :class:`EgocentricConfig`, make
training feasible on a CPU (and every results row states them):

- resolution: ``size`` x ``size`` pixels for both RGB and depth, 96 by default (VLN-CE: RGB
  224, depth 256), giving a 3 x 3 RGB grid;
- a pose lattice with nearest-pose lookup: positions snap to a ``lattice`` metre grid and
  headings to ``heading_bins`` directions; each lattice pose is rendered and encoded once, on
  first visit, and its features are cached (in memory, and on disk with ``cache_dir``), so
  epochs, DAgger rounds and experiment rows that revisit a pose cost a dictionary lookup.
  ``lattice = 0`` renders the exact pose every step (no cache).

Observation keys: ``rgb_features`` (B, 1280, g*g) and ``depth_features`` (B, C, g*g) float32.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load as load_arrays
from safetensors.numpy import save as save_arrays

from vlnkit.config import ConfigBase, option
from vlnkit.envs.core import ArraySpec, EnvState, ObsSpec, TargetLayout
from vlnkit.envs.depth_encoder import CAMERA_ABOVE_FLOOR, DepthEncoder, normalized_depth
from vlnkit.errors import ConfigError, DataFormatError, UnknownScanError
from vlnkit.io import atomic_open
from vlnkit.pretrained import efficientnet_lite0, imagenet_input
from vlnkit.scenes.procedural.coords import floor_height, storey_of
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.render import Camera, render

RGB_DIM = 1280  # EfficientNet-Lite0 channels
PoseKey = tuple[str, int, int, int, int]  # (scan, storey, lattice i, lattice j, heading bin)


@dataclass(frozen=True)
class EgocentricConfig(ConfigBase):
    """How egocentric views are rendered, encoded and cached (the approximations are fields)."""

    size: int = option(
        96, help="rendered width = height in pixels, RGB and depth (VLN-CE: 224 RGB, 256 depth)"
    )
    hfov: float = option(90.0, help="horizontal field of view in degrees (VLN-CE: 90)")
    lattice: float = option(
        0.1, help="pose lattice step in metres (positions snap to it); 0 renders exact poses"
    )
    heading_bins: int = option(72, help="headings snap to this many directions (72: 5 deg) when lattice > 0")
    depth_weights: str = option(
        "", help="pretrained depth encoder (safetensors); empty: pretrain one on the training houses"
    )
    cache_dir: str = option(
        "", help="folder for the on-disk feature cache (one file per scan); empty: memory only"
    )

    def validate(self) -> None:
        if not 32 <= self.size <= 512:
            self.fail("size", "pixels in 32..512", self.size)
        if not 0 < self.hfov < 180:
            self.fail("hfov", "degrees in (0, 180)", self.hfov)
        if not 0 <= self.lattice <= 1:
            self.fail("lattice", "metres in [0, 1]", self.lattice)
        if self.heading_bins < 4:
            self.fail("heading_bins", "an integer >= 4", self.heading_bins)

    def approximation(self) -> str:
        """One line naming the approximations, for configs and results."""
        pose = (
            f"pose lattice {self.lattice:g} m / {360 / self.heading_bins:g} deg (nearest pose)"
            if self.lattice > 0
            else "exact poses"
        )
        return f"{self.size}x{self.size} px RGB-D, {pose}"

    def digest(self) -> str:
        """Hash of what determines a cached feature (cache files carry it in their names)."""
        key = json.dumps([self.size, self.hfov, self.lattice, self.heading_bins], sort_keys=True)
        return hashlib.sha256(key.encode()).hexdigest()[:10]


class RgbEncoder:
    """ImageNet EfficientNet-Lite0 (weights from its PyPI wheel): images -> (N, 1280, g*g) feature grids."""

    def __init__(self) -> None:
        self.model = efficientnet_lite0("EfficientNet-Lite0 features of egocentric views")

    @torch.inference_mode()
    def encode(self, images: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) uint8 -> (N, 1280, g*g) float32."""
        fmap = self.model.extract_features(imagenet_input(images))  # (N, 1280, g, g)
        return np.ascontiguousarray(fmap.flatten(2).numpy(), dtype=np.float32)  # (N, 1280, g*g)


def rgb_grid(size: int) -> int:
    """g, the side of EfficientNet-Lite0's feature grid for a size x size image (stride 32, rounded up)."""
    return math.ceil(size / 32)


class EgocentricObservation:
    """Observation builder: encoded RGB and depth of each agent's current view (lattice-cached).

    ``houses`` maps scan ids to procedural houses (a user with Matterport meshes would supply a
    renderer with the same ``render_batch`` role); ``depth`` is a pretrained :class:`DepthEncoder`.
    ``renders`` and ``lookups`` count rendered poses and all lookups (for benchmarks).
    """

    def __init__(
        self,
        houses: Mapping[str, House],
        depth: DepthEncoder,
        config: EgocentricConfig | None = None,
        rgb: RgbEncoder | None = None,
    ) -> None:
        self.houses = dict(houses)
        self.config = config or EgocentricConfig()
        self.camera = Camera(self.config.size, self.config.size, hfov=self.config.hfov)
        self.depth = depth.eval()
        self.rgb = rgb or RgbEncoder()
        self.cells = rgb_grid(self.config.size) ** 2
        self._cache: dict[PoseKey, tuple[np.ndarray, np.ndarray]] = {}
        self._loaded: set[str] = set()
        self.renders = self.lookups = 0

    def spec(self, targets: TargetLayout | None) -> ObsSpec:
        """``rgb_features`` (1280, g*g) and ``depth_features`` (C, g'*g') float32 per agent."""
        d = self.depth.channels, self.depth.grid**2
        return {
            "rgb_features": ArraySpec("float32", (RGB_DIM, self.cells)),
            "depth_features": ArraySpec("float32", d),
        }

    def pose_key(self, scan: str, position: np.ndarray, heading: float) -> PoseKey:
        """The lattice pose nearest to an agent's pose (its cache key)."""
        c = self.config
        if c.lattice <= 0:
            raise ConfigError("EgocentricObservation.pose_key: lattice is 0 (exact poses are not cached)")
        i, j = round(float(position[0]) / c.lattice), round(float(position[1]) / c.lattice)
        h = round(heading / (2 * math.pi) * c.heading_bins) % c.heading_bins
        return scan, storey_of(float(position[2])), i, j, h

    def key_pose(self, key: PoseKey) -> tuple[np.ndarray, float]:
        """The camera position (3,) and heading of a lattice pose."""
        _, storey, i, j, h = key
        pos = np.array(
            [i * self.config.lattice, j * self.config.lattice, floor_height(storey, CAMERA_ABOVE_FLOOR)]
        )
        return pos, h * 2 * math.pi / self.config.heading_bins

    def build(self, state: EnvState) -> dict[str, np.ndarray]:
        """Features of every agent's view (B, ...), rendering only poses not seen before."""
        scans = [state.scans[int(m)] for m in state.scan]
        if self.config.lattice <= 0:
            poses = [
                (s, p + np.array([0, 0, CAMERA_ABOVE_FLOOR]), float(h))
                for s, p, h in zip(scans, state.position, state.heading, strict=True)
            ]
            rgb, depth = self.render_encode(poses)
            return {"rgb_features": rgb, "depth_features": depth}
        keys = [
            self.pose_key(s, p, float(h))
            for s, p, h in zip(scans, state.position, state.heading, strict=True)
        ]
        self.lookups += len(keys)
        for scan in set(scans) - self._loaded:
            self._load(scan)
        missing = list(dict.fromkeys(k for k in keys if k not in self._cache))
        if missing:
            poses = [(k[0], *self.key_pose(k)) for k in missing]
            rgb, depth = self.render_encode(poses)
            for n, k in enumerate(missing):
                self._cache[k] = (rgb[n].astype(np.float16), depth[n].astype(np.float16))
        rows = [self._cache[k] for k in keys]
        return {
            "rgb_features": np.stack([r for r, _ in rows]).astype(np.float32),  # (B, 1280, g*g)
            "depth_features": np.stack([d for _, d in rows]).astype(np.float32),
        }  # (B, C, g'*g')

    def render_encode(self, poses: list[tuple[str, np.ndarray, float]]) -> tuple[np.ndarray, np.ndarray]:
        """Render and encode camera poses ``(scan, position, heading)``: (N, 1280, g*g), (N, C, g'*g')."""
        images, depths = [], []
        for scan, pos, heading in poses:
            house = self.houses.get(scan)
            if house is None:
                raise UnknownScanError(
                    f"egocentric observations: no house for scan {scan!r} (houses: {sorted(self.houses)[:5]})"
                )
            storey = storey_of(float(pos[2]), CAMERA_ABOVE_FLOOR)
            frame = render(house, pos.tolist(), heading, camera=self.camera, storey=storey)
            images.append(frame.rgb)
            depths.append(normalized_depth(frame.depth))
        self.renders += len(poses)
        rgb = self.rgb.encode(np.stack(images))  # (N, 1280, g*g)
        with torch.inference_mode():
            d = self.depth(torch.from_numpy(np.stack(depths))[:, None]).flatten(2).numpy()  # (N, C, g'*g')
        return rgb, d.astype(np.float32)

    # ------------------------------------------------------------------ the on-disk cache

    def _cache_file(self, scan: str) -> Path:
        return (
            Path(self.config.cache_dir) / f"{scan}-{self.config.digest()}-{self._depth_digest()}.safetensors"
        )

    def _depth_digest(self) -> str:
        h = hashlib.sha256()
        for v in self.depth.state_dict().values():
            h.update(v.detach().cpu().numpy().tobytes())
        return h.hexdigest()[:10]

    def _load(self, scan: str) -> None:
        """Read a scan's cached features once (when cache_dir is set and its file exists)."""
        self._loaded.add(scan)
        if not self.config.cache_dir or not self._cache_file(scan).is_file():
            return
        path = self._cache_file(scan)
        try:
            arrays = load_arrays(path.read_bytes())
        except (SafetensorError, ValueError) as err:
            raise DataFormatError(
                f"corrupted feature cache: {err} (delete it to rebuild)", path=path
            ) from None
        for (i, j, st, h), r, d in zip(arrays["keys"].tolist(), arrays["rgb"], arrays["depth"], strict=True):
            self._cache.setdefault((scan, st, i, j, h), (r, d))

    def save_cache(self) -> int:
        """Write every scan's cached features to cache_dir (atomically); the number of poses written."""
        if not self.config.cache_dir:
            return 0
        by_scan: dict[str, list[tuple[PoseKey, tuple[np.ndarray, np.ndarray]]]] = {}
        for k, v in self._cache.items():
            by_scan.setdefault(k[0], []).append((k, v))
        for scan, items in by_scan.items():
            keys = np.array(
                [[k[2], k[3], k[1], k[4]] for k, _ in items], dtype=np.int64
            )  # (N, 4) i, j, storey, h
            data: dict[str, Any] = {
                "keys": keys,
                "rgb": np.ascontiguousarray(np.stack([v[0] for _, v in items])),
                "depth": np.ascontiguousarray(np.stack([v[1] for _, v in items])),
            }
            with atomic_open(self._cache_file(scan), "wb") as handle:
                handle.write(save_arrays(data))
        return len(self._cache)
