"""Robustness of a backdoor to image preprocessing (Sec. 4.4, Fig. 6): hue, brightness, contrast, saturation.

Each transform maps (N, H, W, 3) uint8 views to views of the same shape; ``strength`` is the
factor (brightness, contrast, saturation: 1 = unchanged) or the hue rotation in degrees. The
scene is preprocessed after the trigger is in it (planted or attached), as a defender who
preprocesses every camera image would.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vlnkit.errors import UnknownNameError

_GRAY = np.array([0.299, 0.587, 0.114], np.float32)
_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], np.float32)
_FROM_YIQ = np.linalg.inv(_TO_YIQ).astype(np.float32)


def _clip(x: np.ndarray) -> np.ndarray:
    return np.clip(x + 0.5, 0, 255).astype(np.uint8)


def brightness(images: np.ndarray, factor: float) -> np.ndarray:
    """Pixels times ``factor``."""
    return _clip(images.astype(np.float32) * factor)


def contrast(images: np.ndarray, factor: float) -> np.ndarray:
    """Each image pushed away from (factor > 1) or toward its mean grey."""
    x = images.astype(np.float32)
    mean = (x @ _GRAY).mean(axis=(-1, -2), keepdims=True)[..., None]  # (N, 1, 1, 1)
    return _clip(mean + (x - mean) * factor)


def saturation(images: np.ndarray, factor: float) -> np.ndarray:
    """Each pixel pushed away from (factor > 1) or toward its own grey."""
    x = images.astype(np.float32)
    gray = (x @ _GRAY)[..., None]  # (N, H, W, 1)
    return _clip(gray + (x - gray) * factor)


def hue(images: np.ndarray, degrees: float) -> np.ndarray:
    """Hue rotated by ``degrees`` (a rotation of the chroma plane in YIQ)."""
    a = np.deg2rad(degrees)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]], np.float32)
    m = _FROM_YIQ @ rot @ _TO_YIQ  # (3, 3)
    return _clip(images.astype(np.float32) @ m.T)


TRANSFORMS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    "hue": hue,
    "brightness": brightness,
    "contrast": contrast,
    "saturation": saturation,
}
STRENGTHS = {"hue": (30.0, 90.0), "brightness": (0.6, 1.4), "contrast": (0.6, 1.4), "saturation": (0.3, 1.7)}


def preprocess(name: str, images: np.ndarray, strength: float) -> np.ndarray:
    """``images`` under the named transform."""
    if name not in TRANSFORMS:
        raise UnknownNameError("preprocessing", name, TRANSFORMS)
    return TRANSFORMS[name](images, strength)
