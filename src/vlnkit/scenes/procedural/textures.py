"""Procedural surface textures, computed from a hit point's surface coordinates (metres).

Every texture maps surface coordinates ``(u, v)`` to a pattern ``(factor, white)`` that makes
the colour ``base * factor + white``, so a surface looks the same from any viewpoint and no
image files are needed. Patterns are a few centimetres or larger so that they
survive 224 x 224 renders, and differ enough in structure (stripes, grids, speckle, veins,
weave) that an ImageNet encoder tells them apart. All arithmetic is float32 and deterministic.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vlnkit.scenes.procedural.house import TEXTURES

EXTRA_TEXTURES = ("diagonal",)  # render-only patterns (door trims), after the house model's TEXTURES
ALL_TEXTURES = (*TEXTURES, *EXTRA_TEXTURES)


def texture_index(name: str) -> int:
    """Index of a texture name in ``ALL_TEXTURES``; unknown names fall back to ``plain`` (0)."""
    return ALL_TEXTURES.index(name) if name in ALL_TEXTURES else 0


def hash2(i: np.ndarray, j: np.ndarray, seed: int = 0) -> np.ndarray:
    """Deterministic per-cell random numbers in [0, 1) for integer cell coordinates."""
    h = i.astype(np.int32).view(np.uint32) * np.uint32(73856093)  # (N,)
    h ^= j.astype(np.int32).view(np.uint32) * np.uint32(19349663)
    h ^= np.uint32((seed * 83492791) & 0xFFFFFFFF)
    h ^= h >> np.uint32(13)
    h *= np.uint32(1274126177)
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))  # (N,)


def value_noise(u: np.ndarray, v: np.ndarray, seed: int = 0) -> np.ndarray:
    """Smooth value noise in [0, 1) with unit-sized cells."""
    iu, iv = np.floor(u), np.floor(v)  # (N,)
    fu, fv = u - iu, v - iv
    fu = fu * fu * (3 - 2 * fu)  # smoothstep
    fv = fv * fv * (3 - 2 * fv)
    a, b = hash2(iu, iv, seed), hash2(iu + 1, iv, seed)
    c, d = hash2(iu, iv + 1, seed), hash2(iu + 1, iv + 1, seed)
    return (a + (b - a) * fu) + ((c + (d - c) * fu) - (a + (b - a) * fu)) * fv  # (N,)


Pattern = tuple[np.ndarray, np.ndarray | float]  # colour = base * factor + white, per point


def plain(u: np.ndarray, v: np.ndarray) -> Pattern:
    """Flat paint with a faint, slow waviness (cheap: most walls are plain)."""
    return 0.97 + 0.03 * np.sin(u * 2.3 + np.sin(v * 1.7) * 1.5), 0.0


def wood(u: np.ndarray, v: np.ndarray) -> Pattern:
    """Planks 18 cm wide along u, each with its own shade and a wavy grain."""
    plank = np.floor(v / 0.18)  # (N,)
    shade = 0.8 + 0.35 * hash2(plank, np.floor(u / 1.2 + hash2(plank, plank, 7) * 3), 1)
    wobble = 0.04 * value_noise(u * 1.5, plank * 3.7, 2)
    grain = 0.5 + 0.5 * np.sin((v + wobble) * 120.0 + u * 2.0)
    factor = shade * (0.72 + 0.28 * grain)
    factor[(v / 0.18 - plank) < 0.05] *= 0.45  # the gaps between planks
    return factor, 0.0


def tile(u: np.ndarray, v: np.ndarray) -> Pattern:
    """Square 40 cm tiles with light grout and a per-tile tone."""
    fu, fv = u / 0.4, v / 0.4
    iu, iv = np.floor(fu), np.floor(fv)  # (N,)
    factor = 0.88 + 0.2 * hash2(iu, iv, 3)
    grout = (((fu - iu) < 0.06) | ((fv - iv) < 0.06)).astype(np.float32)
    return factor * (1 - grout), 0.82 * grout


def carpet(u: np.ndarray, v: np.ndarray) -> Pattern:
    """Dense speckle over a blotchy low-frequency tone."""
    speck = hash2(np.floor(u / 0.02), np.floor(v / 0.02), 4)  # (N,)
    return 0.62 + 0.3 * speck + 0.25 * value_noise(u * 2.5, v * 2.5, 5), 0.0


def stripes(u: np.ndarray, v: np.ndarray) -> Pattern:
    """Bold 15 cm stripes across u, alternating the colour with a pale version of it."""
    band = 0.7 * (np.floor(u / 0.15) % 2).astype(np.float32)  # (N,)
    return 1 - band, band


def checker(u: np.ndarray, v: np.ndarray) -> Pattern:
    """A 30 cm checkerboard of the colour and a dark version of it."""
    odd = ((np.floor(u / 0.3) + np.floor(v / 0.3)) % 2).astype(np.float32)  # (N,)
    return 1.0 - 0.6 * odd, 0.0


def marble(u: np.ndarray, v: np.ndarray) -> Pattern:
    """A pale stone (the colour mixed with white) with dark turbulent veins."""
    turb = value_noise(u * 2, v * 2, 6) + 0.5 * value_noise(u * 5, v * 5, 7)  # (N,)
    tone = 0.55 + 0.45 * np.sqrt(np.abs(np.sin((u + v) * 4.0 + turb * 6.0)))
    return 0.35 * tone, 0.65 * tone


def fabric(u: np.ndarray, v: np.ndarray) -> Pattern:
    """A plaid: wide crossing bands over a fine weave."""
    weave = 0.85 + 0.15 * np.sin(u * 160.0) * np.sin(v * 160.0)  # (N,)
    bands = ((u / 0.25) % 1 < 0.3).astype(np.float32) + ((v / 0.25) % 1 < 0.3).astype(np.float32)
    return weave * (1.0 - 0.28 * bands), 0.0


def diagonal(u: np.ndarray, v: np.ndarray) -> Pattern:
    """Hazard-tape stripes at 45 degrees, 12 cm apart, of the colour and a pale version of it."""
    band = 0.8 * (np.floor((u + v) / 0.12) % 2).astype(np.float32)  # (N,)
    return 1 - band, band


TEXTURE_FNS: tuple[Callable[[np.ndarray, np.ndarray], Pattern], ...] = (
    plain, wood, tile, carpet, stripes, checker, marble, fabric, diagonal)
if tuple(fn.__name__ for fn in TEXTURE_FNS) != ALL_TEXTURES:
    raise ImportError("textures.TEXTURE_FNS must follow ALL_TEXTURES")  # a programming error


def apply_textures(texture: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-point (factor, white) arrays (N,): colour = base * factor + white, for texture ids (N,)."""
    factor = np.empty(len(u), np.float32)
    white = np.zeros(len(u), np.float32)
    present = np.flatnonzero(np.bincount(texture, minlength=len(TEXTURE_FNS)))
    for tex in present:
        sel = slice(None) if len(present) == 1 else np.flatnonzero(texture == tex)
        f, w = TEXTURE_FNS[int(tex)](u[sel], v[sel])
        factor[sel] = f
        white[sel] = w
    return factor, white
