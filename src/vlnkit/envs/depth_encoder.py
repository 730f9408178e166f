"""A small depth CNN for egocentric continuous observations, pretrained by depth auto-encoding.

VLN-CE encodes depth with a ResNet-50 pretrained on point-goal navigation (DD-PPO on
Gibson). No such weights exist offline here, so :func:`pretrain_depth_encoder` trains a
four-layer CNN as the encoder of a depth auto-encoder on views rendered at random navigable
poses of a set of procedural houses (the training houses only), in a minute of CPU. Depth is
clipped to ``MAX_DEPTH`` metres and scaled to [0, 1] (VLN-CE: 10 m, normalized); the encoder
turns an (S, S) depth image into a (C, g, g) grid of features (``DepthEncoder.out_shape``).
Weights are saved with safetensors (never pickle) next to a JSON of the encoder's sizes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save
from torch import nn

from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.io import atomic_open, read_json, write_json
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.occupancy import OccupancyMap
from vlnkit.scenes.procedural.render import Camera, render

MAX_DEPTH = 10.0  # metres; VLN-CE's depth sensor range
DEPTH_CHANNELS = 32  # the default depth encoder's feature channels
CAMERA_ABOVE_FLOOR = 1.25  # metres; VLN-CE's RGB-D sensor height on a 1.5 m agent


def normalized_depth(depth: np.ndarray) -> np.ndarray:
    """(..., H, W) metres -> [0, 1] (clipped at MAX_DEPTH; nothing hit reads as far)."""
    far = np.where(depth <= 0, MAX_DEPTH, depth)
    return (np.clip(far, 0.0, MAX_DEPTH) / MAX_DEPTH).astype(np.float32)


class DepthEncoder(nn.Module):
    """(N, 1, S, S) normalized depth -> (N, channels, grid, grid): four stride-2 convolutions, pooled."""

    def __init__(self, channels: int = DEPTH_CHANNELS, grid: int = 3) -> None:
        super().__init__()
        if channels < 1 or grid < 1:
            raise ConfigError(f"DepthEncoder: expected channels, grid >= 1, got {channels}, {grid}")
        self.channels, self.grid = channels, grid
        self.net = nn.Sequential(
            nn.Conv2d(1, 16, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(32, channels, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(grid),
        )

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        """(N, 1, S, S) -> (N, C, g, g)."""
        out: torch.Tensor = self.net(depth)
        return out


class DepthDecoder(nn.Module):
    """(N, C, g, g) -> (N, 1, S, S) depth in [0, 1]: the auto-encoder's other half (pretraining only)."""

    def __init__(self, channels: int, grid: int, size: int) -> None:
        super().__init__()
        self.size = size
        self.fc = nn.Linear(channels * grid * grid, 32 * 6 * 6)
        self.net = nn.Sequential(
            nn.ConvTranspose2d(32, 32, 4, stride=2, padding=1),
            nn.ReLU(),  # 12
            nn.ConvTranspose2d(32, 16, 4, stride=2, padding=1),
            nn.ReLU(),  # 24
            nn.ConvTranspose2d(16, 8, 4, stride=2, padding=1),
            nn.ReLU(),  # 48
            nn.ConvTranspose2d(8, 1, 4, stride=2, padding=1),  # 96
        )

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """(N, C, g, g) -> (N, 1, S, S)."""
        x = torch.relu(self.fc(z.flatten(1))).view(-1, 32, 6, 6)  # (N, 32, 6, 6)
        y = self.net(x)  # (N, 1, 96, 96)
        y = nn.functional.interpolate(y, size=(self.size, self.size), mode="bilinear", align_corners=False)
        return torch.sigmoid(y)  # (N, 1, S, S)


def random_depth_views(houses: Sequence[House], camera: Camera, count: int, seed: int) -> np.ndarray:
    """(count, S, S) normalized depth rendered at random navigable poses of the houses (storey 0)."""
    rng = np.random.default_rng(seed)
    maps = [OccupancyMap(h, 0) for h in houses]
    cells = [np.argwhere(m.navigable) for m in maps]
    out = np.empty((count, camera.height, camera.width), np.float32)
    for k in range(count):
        h = int(rng.integers(len(houses)))
        i, j = cells[h][rng.integers(len(cells[h]))]
        x, y = maps[h].to_world(i, j)
        frame = render(
            houses[h],
            (float(x), float(y), CAMERA_ABOVE_FLOOR),
            float(rng.random() * 2 * math.pi),
            camera=camera,
            storey=0,
            shading=False,
        )
        out[k] = normalized_depth(frame.depth)
    return out


def pretrain_depth_encoder(
    houses: Sequence[House],
    *,
    size: int = 96,
    channels: int = 32,
    grid: int = 3,
    views: int = 600,
    epochs: int = 8,
    seed: int = 0,
) -> tuple[DepthEncoder, float]:
    """Train a DepthEncoder as a depth auto-encoder on ``views`` random renders; (encoder, final L1 error)."""
    if not houses:
        raise ConfigError("pretrain_depth_encoder: expected at least one house")
    torch.manual_seed(seed)
    data = torch.from_numpy(random_depth_views(houses, Camera(size, size, hfov=90), views, seed))[:, None]
    enc, dec = DepthEncoder(channels, grid), DepthDecoder(channels, grid, size)
    opt = torch.optim.Adam([*enc.parameters(), *dec.parameters()], lr=2e-3)
    gen = torch.Generator().manual_seed(seed)
    err = float("nan")
    for _ in range(epochs):
        total = 0.0
        for idx in torch.randperm(len(data), generator=gen).split(32):
            x = data[idx]  # (n, 1, S, S)
            loss = (dec(enc(x)) - x).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        err = total / len(data)
    return enc.eval(), err


def save_depth_encoder(encoder: DepthEncoder, path: str | Path, info: dict[str, float | int | str]) -> None:
    """Write the encoder's weights (safetensors) and ``{path}.json`` (sizes and ``info``), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as handle:
        handle.write(save({k: v.contiguous() for k, v in encoder.state_dict().items()}))
    write_json(
        path.with_name(path.name + ".json"), {"channels": encoder.channels, "grid": encoder.grid, **info}
    )


def load_depth_encoder(path: str | Path) -> DepthEncoder:
    """A DepthEncoder saved by :func:`save_depth_encoder`; a named error when absent or unfit."""
    path = Path(path)
    meta_path = path.with_name(path.name + ".json")
    if not path.is_file() or not meta_path.is_file():
        raise DataFormatError(
            "no depth encoder here (expected the weights and their .json; pretrain one "
            "with vlnkit.envs.depth_encoder.pretrain_depth_encoder)",
            path=path,
        )
    meta = read_json(meta_path)
    if not isinstance(meta, dict) or not all(isinstance(meta.get(k), int) for k in ("channels", "grid")):
        raise DataFormatError("expected integer 'channels' and 'grid'", path=meta_path, field="channels")
    enc = DepthEncoder(meta["channels"], meta["grid"])
    try:
        enc.load_state_dict(load_file(str(path)), strict=True)
    except (RuntimeError, ValueError) as err:
        raise DataFormatError(f"weights do not fit a DepthEncoder: {err}", path=path) from None
    return enc.eval()
