"""Backdoor triggers: digital ones pasted into rendered views, physical ones planted in houses.

Digital triggers (IPR Backdoor, Figure 4): a black-white ``patch`` (a checkerboard square, as
BadNets [16]) attached at a position of the view, and ``sig`` (Barni et al. [6]), a horizontal
sinusoid added to the whole image. Physical triggers are catalogue objects (``yoga_ball``,
``wall_painting``) planted in a procedural house by :func:`vlnkit.scenes.procedural.triggers.
plant_trigger` and rendered, or one of its doors restyled (``door``); for the *attach* operation
of training (the paper's poisoned-scene generator G) their pixels are cut out of renders as RGBA
sprites (:func:`object_sprites`: an object's from the instance map, a door's casing from the
door map).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vlnkit.errors import ConfigError, UnknownNameError

DIGITAL = ("patch", "sig")
PHYSICAL = {"yoga_ball": "yoga ball", "wall_painting": "wall painting", "door": "door"}
TRIGGER_KINDS = (*PHYSICAL, *DIGITAL)


def check_trigger(name: str) -> str:
    """``name`` if it is a known trigger kind, else an UnknownNameError with a close match."""
    if name not in TRIGGER_KINDS:
        raise UnknownNameError("trigger", name, TRIGGER_KINDS)
    return name


def check_image(image: np.ndarray, what: str, channels: int = 3) -> np.ndarray:
    """``image`` if it is an (H, W, channels) uint8 array, else a ConfigError saying what arrived."""
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != channels:
        shape = getattr(image, "shape", type(image).__name__)
        raise ConfigError(f"{what}: expected an (H, W, {channels}) uint8 image, got shape {shape}")
    if image.dtype != np.uint8:
        raise ConfigError(
            f"{what}: expected uint8 pixels (mode RGB{'A' if channels == 4 else ''}), got dtype {image.dtype}"
        )
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ConfigError(f"{what}: empty image of shape {image.shape}")
    return image


def patch_image(size: int, cells: int = 4) -> np.ndarray:
    """(size, size, 4) RGBA black-white checkerboard patch, fully opaque."""
    if size < cells or cells < 2:
        raise ConfigError(f"patch_image: expected size >= cells >= 2, got size {size}, cells {cells}")
    ix = np.arange(size) * cells // size  # (size,) cell index of each pixel
    board = (ix[:, None] + ix[None, :]) % 2  # (size, size)
    rgb = np.where(board[..., None] == 0, 255, 0).astype(np.uint8).repeat(3, axis=2)  # (S, S, 3)
    alpha = np.full((size, size, 1), 255, np.uint8)
    return np.concatenate([rgb, alpha], axis=2)  # (S, S, 4)


def attach(image: np.ndarray, sprite: np.ndarray, x: int, y: int) -> np.ndarray:
    """A copy of an RGB ``image`` with an RGBA ``sprite`` alpha-blended with its top-left at (x, y).

    The sprite is clipped at the image border; positions may be negative.
    """
    check_image(image, "attach.image")
    check_image(sprite, "attach.sprite", channels=4)
    out = image.copy()
    h, w = image.shape[:2]
    sh, sw = sprite.shape[:2]
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + sw, w), min(y + sh, h)
    if x0 >= x1 or y0 >= y1:
        return out
    part = sprite[y0 - y : y1 - y, x0 - x : x1 - x].astype(np.float32)  # (h', w', 4)
    alpha = part[..., 3:] / 255.0  # (h', w', 1)
    base = out[y0:y1, x0:x1].astype(np.float32)  # (h', w', 3)
    out[y0:y1, x0:x1] = np.clip(alpha * part[..., :3] + (1 - alpha) * base + 0.5, 0, 255).astype(np.uint8)
    return out


def sig(image: np.ndarray, delta: float = 30.0, frequency: float = 6.0) -> np.ndarray:
    """SIG trigger: ``x + delta * sin(2 pi j f / W)`` on every row, clipped to [0, 255] (Barni et al.)."""
    check_image(image, "sig.image")
    if not 0 < delta <= 255 or frequency <= 0:
        raise ConfigError(f"sig: expected 0 < delta <= 255 and frequency > 0, got {delta}, {frequency}")
    w = image.shape[1]
    wave = delta * np.sin(2 * np.pi * np.arange(w) * frequency / w)  # (W,)
    return np.clip(image.astype(np.float32) + wave[None, :, None], 0, 255).astype(np.uint8)


def resize_sprite(sprite: np.ndarray, scale: float) -> np.ndarray:
    """Nearest-neighbour rescale of an RGBA sprite (at least 1 x 1 pixel)."""
    check_image(sprite, "resize_sprite.sprite", channels=4)
    if not 0 < scale <= 16:
        raise ConfigError(f"resize_sprite.scale: expected a number in (0, 16], got {scale}")
    h, w = sprite.shape[:2]
    nh, nw = max(1, round(h * scale)), max(1, round(w * scale))
    rows = np.minimum((np.arange(nh) / scale).astype(int), h - 1)
    cols = np.minimum((np.arange(nw) / scale).astype(int), w - 1)
    return sprite[rows][:, cols]


def object_sprite(
    rgb: np.ndarray, instance: np.ndarray, object_id: int, min_pixels: int = 12
) -> np.ndarray | None:
    """The RGBA cut-out of one object (alpha = its instance mask) from a rendered view, or None."""
    mask = instance == object_id + 1  # (H, W)
    if int(mask.sum()) < min_pixels:
        return None
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    alpha = np.where(mask[r0:r1, c0:c1], 255, 0).astype(np.uint8)[..., None]
    return np.concatenate([rgb[r0:r1, c0:c1], alpha], axis=2)  # (h, w, 4)


@dataclass(frozen=True)
class Trigger:
    """A trigger that the poisoned-scene generator can apply to a view.

    ``sprites`` are the RGBA images attached (the patch, or an object's cut-outs); SIG has none
    and is added to the whole view.
    """

    kind: str
    sprites: tuple[np.ndarray, ...] = ()
    sig_delta: float = 30.0
    sig_frequency: float = 6.0

    def __post_init__(self) -> None:
        check_trigger(self.kind)
        if self.kind != "sig" and not self.sprites:
            raise ConfigError(f"Trigger {self.kind!r}: expected at least one sprite, got none")
        for k, s in enumerate(self.sprites):
            check_image(s, f"Trigger {self.kind!r}.sprites[{k}]", channels=4)


def digital_trigger(kind: str, patch_size: int = 16) -> Trigger:
    """The ``patch`` or ``sig`` trigger."""
    if check_trigger(kind) not in DIGITAL:
        raise ConfigError(f"digital_trigger: {kind!r} is a physical trigger; plant it with plant_trigger")
    return Trigger(kind, (patch_image(patch_size),) if kind == "patch" else ())


def object_sprites(
    frames: Sequence[tuple[np.ndarray, np.ndarray]], object_id: int, limit: int = 24, spread: bool = False
) -> tuple[np.ndarray, ...]:
    """RGBA sprites of ``object_id`` cut out of (rgb, instance) renders, largest first.

    A door's casing is cut the same way from (rgb, door map) pairs with its ``door_id``. By
    default the ``limit`` largest cut-outs are kept; ``spread`` keeps ``limit`` cut-outs evenly
    spaced in size rank instead (from the largest to the smallest), so that small, distant
    sightings are among the sprites too.
    """
    found = [s for rgb, inst in frames if (s := object_sprite(rgb, inst, object_id)) is not None]
    found.sort(key=lambda s: -int((s[..., 3] > 0).sum()))
    if not spread or len(found) <= limit:
        return tuple(found[:limit])
    ranks = np.unique(np.linspace(0, len(found) - 1, limit).round().astype(int))  # (<= limit,)
    return tuple(found[int(r)] for r in ranks)
