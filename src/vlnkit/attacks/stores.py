"""Clean and triggered feature stores written by a (possibly backdoored) pixel encoder.

Keys are the feature stores' ``f"{scan}_{viewpoint}"``; values (36, 1280) float32. A triggered
store differs from the clean one only in the views that show the trigger: one random view of the
middle elevation row with the trigger attached (digital triggers and the attach operation), or
every view whose planted-house render differs from the clean render (physical triggers).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from vlnkit.attacks.encoder import PixelEncoder
from vlnkit.attacks.poison import PoisonConfig, poison_view
from vlnkit.attacks.triggers import Trigger
from vlnkit.envs.features import feature_key

Images = Mapping[str, np.ndarray]  # key -> (36, H, W, 3) uint8
Features = dict[str, np.ndarray]  # key -> (36, D) float32
MIDDLE_ROW = range(12, 24)  # views at elevation 0 (MatterSim's 36-view order: 12 per elevation)


def encode_views(encoder: PixelEncoder, images: Images) -> Features:
    """Every key's 36 views encoded."""
    keys = sorted(images)
    flat = np.concatenate([images[k] for k in keys]) if keys else np.zeros((0, 1, 1, 3), np.uint8)
    feats = encoder.encode(flat)  # (36 N, D)
    return {k: feats[36 * i : 36 * (i + 1)] for i, k in enumerate(keys)}


def attached_views(
    images: Images, trigger: Trigger, seed: int, config: PoisonConfig | None = None
) -> dict[str, tuple[int, np.ndarray]]:
    """Per key: (view index, the view with the trigger attached), the view drawn from the middle row."""
    out = {}
    for k in sorted(images):
        rng = np.random.default_rng([seed, *map(ord, k[-12:])])
        view = int(rng.choice(MIDDLE_ROW))
        out[k] = (view, poison_view(rng, images[k][view], trigger, config))
    return out


def triggered_features(
    encoder: PixelEncoder, clean: Features, attached: Mapping[str, tuple[int, np.ndarray]]
) -> Features:
    """The clean features with each key's attached view re-encoded."""
    keys = sorted(attached)
    feats = encoder.encode(np.stack([attached[k][1] for k in keys])) if keys else None  # (N, D)
    out = {}
    for i, k in enumerate(keys):
        row = clean[k].copy()
        row[attached[k][0]] = feats[i]  # type: ignore[index]
        out[k] = row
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
