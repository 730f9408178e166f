"""A noisy detector: a transform of :class:`PanoramaObjectObservation` (drop, confuse, jitter objects).

Annotated boxes are what a perfect detector would report. To model a real one, the transform
re-draws, at every observation, with its own seeded generator:

* **drop** (rate ``drop``): an object is missed; the remaining ones move up, so the slots
  ``< object_count`` stay the real ones;
* **confuse** (rate ``confuse``): an object is reported under another name of the vocabulary
  (drawn uniformly), and so with that name's feature and mpcat40 category;
* **jitter** (``jitter`` > 0): the box centre's heading and elevation move by a normal draw
  of standard deviation ``jitter`` radians, its width and height scale by ``exp`` of a normal
  draw of standard deviation ``jitter`` (clipped to the image).

It is a transform, not a fork (STYLE 7): it wraps the builder and rewrites its arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlnkit.config import ConfigBase, option
from vlnkit.envs.core import EnvState, ObsSpec, TargetLayout
from vlnkit.envs.geometry import wrap_angle
from vlnkit.envs.object_instances import PanoramaObjectObservation, mpcat40_of


@dataclass(frozen=True)
class DetectorNoiseConfig(ConfigBase):
    """Rates of a noisy object detector (all 0: the annotations as they are)."""

    drop: float = option(0.0, help="probability that an object is missed")
    confuse: float = option(0.0, help="probability that an object is reported under another name")
    jitter: float = option(0.0, help="std of the box-centre angle noise (radians) and log box-size noise")
    seed: int = option(0, help="seed of the noise generator")

    def validate(self) -> None:
        for name in ("drop", "confuse"):  # 1.0 is allowed: a detector that misses or confuses everything
            if not 0.0 <= getattr(self, name) <= 1.0:
                self.fail(name, "a rate in [0, 1]", getattr(self, name))
        if self.jitter < 0:
            self.fail("jitter", "a number >= 0", self.jitter)


class NoisyObjectObservation:
    """``inner``'s observation with detector noise (see the module docstring); same keys, same spec."""

    def __init__(self, inner: PanoramaObjectObservation, config: DetectorNoiseConfig) -> None:
        self.inner = inner
        self.config = config
        self.rng = np.random.default_rng(config.seed)

    def spec(self, targets: TargetLayout | None) -> ObsSpec:
        """The inner builder's spec."""
        return self.inner.spec(targets)

    def build(self, state: EnvState) -> dict[str, np.ndarray]:
        """The inner arrays, dropped, confused and jittered."""
        obs = dict(self.inner.build(state))
        c = self.config
        if c.confuse > 0:
            obs = self._confuse(obs)
        if c.jitter > 0:
            obs = self._jitter(obs)
        if c.drop > 0:
            obs = self._drop(obs)
        return obs

    def _real(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        n = obs["object_names"].shape[1]
        return np.arange(n) < obs["object_count"][:, None]  # (B, N)

    def _confuse(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Some real objects get another vocabulary name (ids 2.., never padding or <unk>)."""
        real = self._real(obs)  # (B, N)
        vocab = self.inner.vocabulary
        if len(vocab) < 4:  # no other real name to confuse with
            return obs
        hit = real & (self.rng.random(real.shape) < self.config.confuse)  # (B, N)
        other = self.rng.integers(2, len(vocab), size=real.shape)  # (B, N)
        names = np.where(hit, other, obs["object_names"])  # (B, N)
        category = obs["object_category"].copy()
        rows, cols = np.nonzero(hit)
        category[rows, cols] = [mpcat40_of(vocab[i]) for i in names[rows, cols].tolist()]
        return {**obs, "object_names": names, "object_category": category,
                "object_features": self.inner.features_of(names)}  # (B, N, F)

    def _jitter(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Box-centre angles and box sizes of real objects perturbed."""
        real = self._real(obs)  # (B, N)
        s = self.config.jitter
        dh, de = self.rng.normal(0, s, real.shape), self.rng.normal(0, s, real.shape)  # (B, N) each
        scale = np.exp(self.rng.normal(0, s, (*real.shape, 2)))  # (B, N, 2)
        heading = wrap_angle(obs["object_heading"] + dh * real)  # (B, N)
        elevation = np.clip(obs["object_elevation"] + de * real, -np.pi / 2, np.pi / 2)  # (B, N)
        size = np.clip(obs["object_size"] * scale, 0.0, 1.0)  # (B, N, 2)
        return {**obs, "object_heading": heading.astype(np.float32),
                "object_elevation": elevation.astype(np.float32), "object_size": size.astype(np.float32)}

    def _drop(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Missed objects removed; the kept ones moved up in their order."""
        real = self._real(obs)  # (B, N)
        keep = real & (self.rng.random(real.shape) >= self.config.drop)  # (B, N)
        order = np.argsort(~keep, axis=1, kind="stable")  # (B, N) kept slots first
        out = {}
        for key, arr in obs.items():
            if key == "object_count":
                continue
            moved = np.take_along_axis(arr, order.reshape(order.shape + (1,) * (arr.ndim - 2)), axis=1)
            kept = np.take_along_axis(keep, order, axis=1).reshape(order.shape + (1,) * (arr.ndim - 2))
            out[key] = (moved * kept).astype(arr.dtype, copy=False)
        out["object_count"] = keep.sum(axis=1).astype(np.int64)  # (B,)
        return out
