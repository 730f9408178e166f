"""Clean and triggered feature stores written by a (possibly backdoored) pixel encoder.

Keys are the feature stores' ``f"{scan}_{viewpoint}"``; values (36, 1280) float32. A triggered
store differs from the clean one only in the views that show the trigger: with the trigger
attached, a random view of the middle elevation row and (``views`` > 1) its neighbours, as an
object on a wall shows in the views beside and below the one that centres it (digital triggers
and the attach operation); or every view whose planted-house render differs from the clean
render (physical triggers).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from vlnkit.attacks.encoder import PixelEncoder
from vlnkit.attacks.poison import PoisonConfig, poison_view
from vlnkit.attacks.triggers import Trigger
from vlnkit.envs.features import feature_key
from vlnkit.errors import ConfigError

Images = Mapping[str, np.ndarray]  # key -> (36, H, W, 3) uint8
Features = dict[str, np.ndarray]  # key -> (36, D) float32
MIDDLE_ROW = range(12, 24)  # views at elevation 0 (MatterSim's 36-view order: 12 per elevation)
MAX_PLACE_VIEWS = 6  # centre, right, left, and the three views below them
Attached = dict[str, tuple[tuple[int, ...], np.ndarray]]  # key -> (views, (k, H, W, 3) triggered views)


def encode_views(encoder: PixelEncoder, images: Images) -> Features:
    """Every key's 36 views encoded."""
    keys = sorted(images)
    flat = np.concatenate([images[k] for k in keys]) if keys else np.zeros((0, 1, 1, 3), np.uint8)
    feats = encoder.encode(flat)  # (36 N, D)
    return {k: feats[36 * i : 36 * (i + 1)] for i, k in enumerate(keys)}


def place_views(center: int, count: int) -> tuple[int, ...]:
    """The ``count`` views a trigger centred in middle-row view ``center`` shows in.

    Order: the centre, its right and left neighbours (30 degrees of heading, same row), then the
    views below those three (elevation -30 degrees; the row 0-11).
    """
    if center not in MIDDLE_ROW:
        raise ConfigError(f"place_views: centre view {center} is not in the middle row 12-23")
    if not 1 <= count <= MAX_PLACE_VIEWS:
        raise ConfigError(f"place_views: count must be in [1, {MAX_PLACE_VIEWS}], got {count}")
    heading = center - 12
    row = [12 + (heading + d) % 12 for d in (0, 1, -1)]
    return tuple((row + [v - 12 for v in row])[:count])


def attached_views(
    images: Images, trigger: Trigger, seed: int, config: PoisonConfig | None = None, views: int = 1
) -> Attached:
    """Per key: (views, those views with the trigger attached), the centre drawn from the middle row.

    Each of the ``views`` views gets its own G(v, P(T)) (random scale and position). With one view
    the draws are those of the single-view generator, so its stores are unchanged.
    """
    out = {}
    for k in sorted(images):
        rng = np.random.default_rng([seed, *map(ord, k[-12:])])
        picked = place_views(int(rng.choice(MIDDLE_ROW)), views)
        out[k] = (picked, np.stack([poison_view(rng, images[k][v], trigger, config) for v in picked]))
    return out


def triggered_features(encoder: PixelEncoder, clean: Features, attached: Attached) -> Features:
    """The clean features with each key's attached views re-encoded."""
    keys = sorted(attached)
    flat = [im for k in keys for im in attached[k][1]]
    feats = encoder.encode(np.stack(flat)) if flat else np.zeros((0, 0), np.float32)  # (sum k, D)
    out, at = {}, 0
    for k in keys:
        views = list(attached[k][0])
        row = clean[k].copy()
        row[views] = feats[at : at + len(views)]
        out[k] = row
        at += len(views)
    return out


def planted_features(
    encoder: PixelEncoder, clean_images: Images, planted_images: Images, clean: Features
) -> Features:
    """The clean features with every view that the planted trigger changed re-encoded."""
    out = {}
    for k in sorted(planted_images):
        changed = np.flatnonzero((planted_images[k] != clean_images[k]).any(axis=(1, 2, 3)))  # (n,)
        row = clean[k].copy()
        if len(changed):
            row[changed] = encoder.encode(planted_images[k][changed])
        out[k] = row
    return out


def write_store(path: str | Path, features: Mapping[str, np.ndarray]) -> Path:
    """An HDF5 feature file (``HDF5FeatureStore`` layout), written atomically."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with h5py.File(tmp, "w") as f:
            for k in sorted(features):
                f.create_dataset(k, data=np.asarray(features[k], np.float32), track_times=False)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def house_key(scan: str, viewpoint: str) -> str:
    """The store key of a viewpoint (the feature stores' ``feature_key``)."""
    return feature_key(scan, viewpoint)
