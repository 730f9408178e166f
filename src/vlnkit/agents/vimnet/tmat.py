"""T-mat (VIM-Net section 4.2): the trajectory memory image and its matcher against direction words.

The path walked since the last landmark is rasterized into a small egocentric image: channel 0
the path (line segments between the visited points), channel 1 the start point. The frame is
the agent's heading at the segment's start (forward is up, right is right), recentred on the
path's bounding box and rescaled so the whole path fits (never zooming in closer than
``min_half_extent`` metres), so the image is re-drawn larger as the path grows. A small CNN
embeds the image; :class:`TrajectoryMatcher` scores it against the sub-instruction's direction
words and the decoder state ``h_{t-1}``: ``phi_t(m_t, h_{t-1})`` in (0, 1).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from vlnkit.agents.vimnet.entities import DIRECTION_WORDS

NUM_DIRECTIONS = len(DIRECTION_WORDS)


def egocentric(points: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """(N, P, 2) world (x, y) -> frame where ``heading`` (N,) (clockwise from +y) points to +y."""
    c, s = torch.cos(heading)[:, None], torch.sin(heading)[:, None]  # (N, 1)
    x, y = points[..., 0], points[..., 1]  # (N, P)
    return torch.stack([x * c - y * s, x * s + y * c], dim=-1)  # (N, P, 2)


def rasterize(points: torch.Tensor, valid: torch.Tensor, heading: torch.Tensor, size: int = 16,
              min_half_extent: float = 2.0) -> torch.Tensor:
    """(N, 2, S, S) images of paths ``points`` (N, P, 2) (valid (N, P), a prefix), start = point 0.

    Row 0 of the image is the far side ahead of the segment's start heading, column S-1 its right.
    """
    n, p, _ = points.shape
    ego = egocentric(points - points[:, :1], heading)  # (N, P, 2)
    ego = torch.round(ego * 1e4) / 1e4  # (N, P, 2) to 0.1 mm, so rotations round to the same pixels
    big = torch.finfo(ego.dtype).max
    lo = torch.where(valid[..., None], ego, torch.full_like(ego, big)).amin(1)  # (N, 2)
    hi = torch.where(valid[..., None], ego, torch.full_like(ego, -big)).amax(1)  # (N, 2)
    centre = (lo + hi) / 2  # (N, 2)
    half = ((hi - lo) / 2).amax(-1).clamp(min=min_half_extent)  # (N,)
    pix = (ego - centre[:, None]) / half[:, None, None] * ((size - 1) / 2) + (size - 1) / 2  # (N, P, 2)
    q = 2 * size  # points drawn along each segment: more than the pixels it can cross
    t = torch.linspace(0.0, 1.0, q, device=points.device)  # (Q,)
    if p > 1:
        seg = pix[:, :-1, None] + (pix[:, 1:, None] - pix[:, :-1, None]) * t[:, None]  # (N, P-1, Q, 2)
        seg_ok = (valid[:, :-1] & valid[:, 1:])[..., None].expand(-1, -1, q)  # (N, P-1, Q)
        line, line_ok = seg.reshape(n, -1, 2), seg_ok.reshape(n, -1)  # (N, M, 2), (N, M)
    else:
        line, line_ok = pix, valid  # a single point draws itself
    line = torch.cat([line, pix[:, :1]], 1)  # (N, M+1, 2): the start point is on the path too
    line_ok = torch.cat([line_ok, valid[:, :1]], 1)  # (N, M+1)
    return torch.stack([_splat(line, line_ok, size), _splat(pix[:, :1], valid[:, :1], size)], 1)


def _splat(pix: torch.Tensor, ok: torch.Tensor, size: int) -> torch.Tensor:
    """(N, S, S) ones at pixel coordinates ``pix`` (N, M, 2) (x = column, y up) where ``ok``."""
    col = pix[..., 0].round().long().clamp(0, size - 1)  # (N, M)
    row = (size - 1 - pix[..., 1].round().long()).clamp(0, size - 1)  # (N, M) y up -> row down
    flat = torch.where(ok, row * size + col, torch.full_like(col, size * size))  # (N, M), dummy pixel
    img = torch.zeros(pix.shape[0], size * size + 1, device=pix.device)  # (N, S*S+1)
    img.scatter_(1, flat, 1.0)
    return img[:, :-1].view(-1, size, size)  # (N, S, S)


class TrajectoryMatcher(nn.Module):
    """phi(m, h_{t-1}): does the memory image match the sub-instruction's direction words."""

    def __init__(self, hidden_size: int, size: int = 16, embed: int = 64) -> None:
        super().__init__()
        self.size = size
        self.cnn = nn.Sequential(
            nn.Conv2d(2, 16, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Flatten(), nn.Linear(32 * (size // 4) ** 2, embed), nn.ReLU())
        self.words = nn.Linear(NUM_DIRECTIONS, embed)
        self.state = nn.Linear(hidden_size, embed)
        self.out = nn.Sequential(nn.Linear(3 * embed, embed), nn.ReLU(), nn.Linear(embed, 1))

    def forward(self, images: torch.Tensor, directions: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """(B, N) scores in (0, 1) of images (B, N, 2, S, S) vs directions (B, ND) and state h (B, H)."""
        b, n = images.shape[:2]
        m = self.cnn(images.flatten(0, 1)).view(b, n, -1)  # (B, N, E)
        d = torch.tanh(self.words(directions))[:, None].expand_as(m)  # (B, N, E)
        s = torch.tanh(self.state(h))[:, None].expand_as(m)  # (B, N, E)
        return torch.sigmoid(self.out(torch.cat([m * d, d, s], -1)).squeeze(-1))  # (B, N)


def direction_vector(directions: tuple[str, ...]) -> list[float]:
    """Multi-hot (ND,) of the direction words of one sub-instruction."""
    out = [0.0] * NUM_DIRECTIONS
    for word in directions:
        out[DIRECTION_WORDS.index(word)] = 1.0
    return out


def heading_of(dx: float, dy: float) -> float:
    """The heading (clockwise from +y, radians) of a displacement."""
    return math.atan2(dx, dy)
