"""Mitigation: fine-pruning of the encoder's output channels, then clean fine-tuning of the agent.

Fine-pruning (Liu et al., 2018) removes the channels of the last layer that stay dormant on
clean data - a backdoor often hides in them - and fine-tunes on clean data. Here the pruned
layer is the pixel encoder's 1280-channel output: ``prune_mask`` keeps the channels most active
on clean views, ``masked_features`` zeroes the rest in a store (clean and triggered alike: the
model itself is pruned), and :func:`vlnkit.attacks.imitation.train_follower` with ``init_from``
fine-tunes the follower on clean episodes (``fraction=0`` is clean fine-tuning alone).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from vlnkit.errors import ConfigError


def prune_mask(clean: Mapping[str, np.ndarray], fraction: float) -> np.ndarray:
    """(D,) bool: the channels kept - all but the ``fraction`` least active on clean features."""
    if not 0.0 <= fraction < 1.0:
        raise ConfigError(f"prune_mask.fraction: expected a number in [0, 1), got {fraction!r}")
    if not clean:
        raise ConfigError("prune_mask: no clean features given")
    mean = np.mean([np.asarray(v, np.float64).mean(axis=0) for v in clean.values()], axis=0)  # (D,)
    order = np.argsort(mean, kind="stable")  # least active first
    keep = np.ones(len(mean), dtype=bool)
    keep[order[: round(fraction * len(mean))]] = False
    return keep


def masked_features(features: Mapping[str, np.ndarray], keep: np.ndarray) -> dict[str, np.ndarray]:
    """Each (36, D) feature array with the pruned channels zeroed."""
    out = {}
    for k, v in features.items():
        if v.shape[-1] != len(keep):
            raise ConfigError(f"masked_features: {k} has {v.shape[-1]} channels, the mask {len(keep)}")
        out[k] = (v * keep[None, :]).astype(np.float32)
    return out
