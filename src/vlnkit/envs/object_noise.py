"""A noisy detector: a transform of :class:`PanoramaObjectObservation` (drop, confuse, jitter objects).

Annotated boxes are what a perfect detector would report. To model a real one, the transform
perturbs them:

* **drop** (rate ``drop``): an object is missed; the remaining ones move up, so the slots
  ``< object_count`` stay the real ones;
* **confuse** (rate ``confuse``): an object is reported under another name of the vocabulary
  (drawn uniformly), and so with that name's feature and mpcat40 category;
* **jitter** (``jitter`` > 0): the box centre's heading and elevation move by a normal draw
  of standard deviation ``jitter`` radians, its width and height scale by ``exp`` of a normal
  draw of standard deviation ``jitter`` (clipped to the image).

**The noise is a pure function of (seed, scan, viewpoint, object slot)**: every draw is a hash
of the seed, the scan and viewpoint ids and the object's slot in the inner builder's order
(largest box first) - a seeded detector that always sees the same panorama the same way, as a
trained detector run on Matterport's fixed panoramas would. So an agent's observation depends
only on where it stands (and the seed), never on the other agents of the batch, on resets or on
how many observations were built before: the env conformance checks (batch independence,
masked reset, determinism) hold with the transform on. The alternative key, (seed, episode,
step), would model a detector whose errors change from one visit to the next, but an env state
carries no episode id, and a detector's errors on one image do not change between visits.
Before this keying, one generator drew for the whole batch at each build, so an agent's noise
depended on its batch neighbours and on resets (it failed ``check_masked_reset``).

It is a transform, not a fork (STYLE 7): it wraps the builder and rewrites its arrays.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from vlnkit.config import ConfigBase, option
from vlnkit.envs.core import EnvState, ObsSpec, TargetLayout
from vlnkit.envs.geometry import wrap_angle
from vlnkit.envs.object_instances import PanoramaObjectObservation, mpcat40_of
from vlnkit.envs.tables import CompiledTables

# streams of the keyed draws (one per kind of noise), and splitmix64's constants
DROP, CONFUSE, CONFUSE_NAME, HEADING, ELEVATION, WIDTH, HEIGHT = range(7)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


def viewpoint_key(scan: str, viewpoint: str) -> int:
    """A stable 64-bit key of a (scan, viewpoint) pair (the same in every process and scan set)."""
    return int.from_bytes(hashlib.blake2b(f"{scan}/{viewpoint}".encode(), digest_size=8).digest(), "little")


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, element-wise on uint64 (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def keyed_uniform(keys: np.ndarray, seed: int, stream: int, slots: int) -> np.ndarray:
    """(B, slots) uniforms in [0, 1), each a pure function of (key, seed, stream, slot)."""
    with np.errstate(over="ignore"):
        salt = _mix(np.asarray(np.uint64(seed) * _GOLDEN + np.uint64(stream)))  # () the seed and stream
        base = _mix(keys.astype(np.uint64) ^ salt)  # (B,)
        x = _mix(base[:, None] + (np.arange(1, slots + 1, dtype=np.uint64) * _GOLDEN)[None, :])  # (B, S)
    return (x >> np.uint64(11)).astype(np.float64) / float(1 << 53)  # (B, S)


def keyed_normal(keys: np.ndarray, seed: int, stream: int, slots: int) -> np.ndarray:
    """(B, slots) standard normals (Box-Muller over two keyed uniform streams)."""
    u1 = keyed_uniform(keys, seed, 2 * stream + 100, slots)  # (B, S)
    u2 = keyed_uniform(keys, seed, 2 * stream + 101, slots)  # (B, S)
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)  # (B, S)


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
        self._keys: tuple[CompiledTables, np.ndarray] | None = None

    def spec(self, targets: TargetLayout | None) -> ObsSpec:
        """The inner builder's spec."""
        return self.inner.spec(targets)

    def keys_for(self, tables: CompiledTables) -> np.ndarray:
        """(V,) uint64 :func:`viewpoint_key` of every compiled viewpoint."""
        if self._keys is None or self._keys[0] is not tables:
            keys = [viewpoint_key(tables.scans[s], vp)
                    for s, vp in zip(tables.vp_scan.tolist(), tables.viewpoint_ids, strict=True)]
            self._keys = (tables, np.array(keys, dtype=np.uint64))
        return self._keys[1]

    def build(self, state: EnvState) -> dict[str, np.ndarray]:
        """The inner arrays, confused, jittered and dropped (keyed draws, see the module docstring)."""
        obs = dict(self.inner.build(state))
        g = state.require_graph("NoisyObjectObservation")
        keys = self.keys_for(g.tables)[g.viewpoint]  # (B,)
        c = self.config
        if c.confuse > 0:
            obs = self._confuse(obs, keys)
        if c.jitter > 0:
            obs = self._jitter(obs, keys)
        if c.drop > 0:
            obs = self._drop(obs, keys)
        return obs

    def _u(self, keys: np.ndarray, stream: int, slots: int) -> np.ndarray:
        return keyed_uniform(keys, self.config.seed, stream, slots)  # (B, slots)

    def _real(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        n = obs["object_names"].shape[1]
        return np.arange(n) < obs["object_count"][:, None]  # (B, N)

    def _confuse(self, obs: dict[str, np.ndarray], keys: np.ndarray) -> dict[str, np.ndarray]:
        """Some real objects get another vocabulary name (ids 2.., never padding, <unk> or their own)."""
        real = self._real(obs)  # (B, N)
        vocab, n = self.inner.vocabulary, real.shape[1]
        if len(vocab) < 4:  # no other real name to confuse with
            return obs
        hit = real & (self._u(keys, CONFUSE, n) < self.config.confuse)  # (B, N)
        own = obs["object_names"]  # (B, N)
        named = own >= 2  # (B, N) a real vocabulary name (not <unk>), to be skipped in the draw
        choices = len(vocab) - 2 - named  # (B, N) names 2..V-1 other than its own
        other = 2 + (self._u(keys, CONFUSE_NAME, n) * choices).astype(np.int64)  # (B, N)
        other = other + (named & (other >= own))  # (B, N) skip the object's own name
        names = np.where(hit, other, own)  # (B, N)
        category = obs["object_category"].copy()
        rows, cols = np.nonzero(hit)
        category[rows, cols] = [mpcat40_of(vocab[i]) for i in names[rows, cols].tolist()]
        return {**obs, "object_names": names, "object_category": category,
                "object_features": self.inner.features_of(names)}  # (B, N, F)

    def _jitter(self, obs: dict[str, np.ndarray], keys: np.ndarray) -> dict[str, np.ndarray]:
        """Box-centre angles and box sizes of real objects perturbed."""
        real = self._real(obs)  # (B, N)
        s, seed, n = self.config.jitter, self.config.seed, real.shape[1]
        dh = s * keyed_normal(keys, seed, HEADING, n)  # (B, N)
        de = s * keyed_normal(keys, seed, ELEVATION, n)  # (B, N)
        scale = np.exp(s * np.stack([keyed_normal(keys, seed, WIDTH, n),
                                     keyed_normal(keys, seed, HEIGHT, n)], axis=-1))  # (B, N, 2)
        heading = wrap_angle(obs["object_heading"] + dh * real)  # (B, N)
        elevation = np.clip(obs["object_elevation"] + de * real, -np.pi / 2, np.pi / 2)  # (B, N)
        size = np.clip(obs["object_size"] * scale, 0.0, 1.0)  # (B, N, 2)
        return {**obs, "object_heading": heading.astype(np.float32),
                "object_elevation": elevation.astype(np.float32), "object_size": size.astype(np.float32)}

    def _drop(self, obs: dict[str, np.ndarray], keys: np.ndarray) -> dict[str, np.ndarray]:
        """Missed objects removed; the kept ones moved up in their order."""
        real = self._real(obs)  # (B, N)
        keep = real & (self._u(keys, DROP, real.shape[1]) >= self.config.drop)  # (B, N)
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
