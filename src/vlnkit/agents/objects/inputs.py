"""Per-object observations (``PanoramaObjectObservation``) -> model inputs of the object modules."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig
from vlnkit.errors import ConfigError

OBJECT_KEYS = ("object_features", "object_size", "object_heading", "object_elevation", "object_category",
               "object_count")


def _fit(arr: np.ndarray, n: int) -> np.ndarray:
    """``arr`` (B, M, ...) cut or zero-padded to (B, n, ...)."""
    if arr.shape[1] >= n:
        return arr[:, :n]
    pad = np.zeros((arr.shape[0], n - arr.shape[1], *arr.shape[2:]), dtype=arr.dtype)
    return np.concatenate([arr, pad], axis=1)


def object_inputs(obs: Mapping[str, Any], config: ObjectModuleConfig) -> dict[str, np.ndarray]:
    """``object_features`` (B, N, F), ``object_box`` (B, N, 2), ``object_heading``/``object_elevation``
    (B, N), ``object_category`` (B, N) long, ``object_mask`` (B, N) bool; N = ``config.max_objects``.

    An observation with more objects than N keeps the first N (the builder's largest first).
    """
    missing = [k for k in OBJECT_KEYS if k not in obs]
    if missing:
        raise ConfigError(f"the observation has no {missing[0]!r}: add PanoramaObjectObservation "
                          "(vlnkit train --objects BBOX) or switch the object module off (objects.enabled)")
    feats = np.asarray(obs["object_features"])
    if feats.shape[-1] != config.feature_dim:
        raise ConfigError(f"ObjectModuleConfig.feature_dim: expected the observation's object feature "
                          f"size {feats.shape[-1]}, got {config.feature_dim}")
    n = config.max_objects
    count = np.minimum(np.asarray(obs["object_count"]), n)  # (B,)
    return {
        "object_features": _fit(feats, n),  # (B, N, F)
        "object_box": _fit(np.asarray(obs["object_size"]), n),  # (B, N, 2)
        "object_heading": _fit(np.asarray(obs["object_heading"]), n),  # (B, N)
        "object_elevation": _fit(np.asarray(obs["object_elevation"]), n),  # (B, N)
        "object_category": _fit(np.asarray(obs["object_category"]), n),  # (B, N)
        "object_mask": np.arange(n) < count[:, None],  # (B, N)
    }
