"""MatterSim's low-level action space with discretized angles: move, turn, look, STOP."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from vlnkit.envs.base import NUM_POSES, BatchedNavEnv, EnvState, Obs
from vlnkit.envs.geometry import NUM_ELEVATIONS, NUM_HEADINGS
from vlnkit.errors import ConfigError


class LowLevelEnv(BatchedNavEnv):
    """Action (B, 3) int: ``(navigable index, heading sign, elevation sign)``, as ``makeAction``.

    The agent first moves to ``navigableLocations[index]`` (index 0 is where it stands), then
    turns 30 deg per heading sign (clockwise positive) and tilts 30 deg per elevation sign,
    clamped to [-30, +30] deg; it does not turn to face where it moved. ``(0, 0, 0)`` is a
    no-op step; ``STOP`` = ``(-1, 0, 0)``. Observations add MatterSim's navigableLocations
    (L = max length): ``navigable_viewpoint`` (B, L) int64 global (index 0 = itself, -1 pad),
    ``navigable_rel_heading`` (B, L), ``navigable_rel_elevation`` (B, L),
    ``navigable_distance`` (B, L) metres, ``navigable_mask`` (B, L) bool,
    ``navigable_count`` (B,) int64 (>= 1).
    """

    STOP: ClassVar[tuple[int, int, int]] = (-1, 0, 0)
    target_prefix: ClassVar[str] = "navigable"
    default_max_steps: ClassVar[int] = 100  # turns and tilts are steps too


    def _allocate(self) -> None:
        super()._allocate()
        t = self.tables
        v, k = t.num_viewpoints, t.max_candidates
        self._l = t.max_navigable
        self._slots = t.nav_slot.reshape(v * NUM_POSES, self._l).astype(np.int64)  # (V*36, L)
        self._counts = t.nav_count.ravel()  # (V*36,) navigable count per pose
        own = np.arange(v)[:, None]
        self._ext_vp = np.concatenate([t.cand_viewpoint, own, np.full((v, 1), -1)], axis=1)  # (V, K+2)
        self._ext_dist = np.concatenate([t.cand_distance, np.zeros((v, 2))], axis=1)  # (V, K+2)
        self._ext_vp_flat = self._ext_vp.ravel()  # (V*(K+2),)
        self._k2 = k + 2

    def _check_actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        b = self.batch_size
        if a.shape != (b, 3) or a.dtype.kind not in "iu":
            raise ConfigError(
                f"LowLevelEnv actions: expected ({b}, 3) integers (navigable index, heading sign, "
                f"elevation sign), got {a.dtype} array of shape {a.shape}"
            )
        a = a.astype(np.int64, copy=False)
        count = self._counts[self._pose]  # (B,)
        index, turn, tilt = a[:, 0], a[:, 1], a[:, 2]
        bad_index = (index < -1) | (index >= count)
        bad_sign = (np.abs(turn) > 1) | (np.abs(tilt) > 1) | ((index == -1) & ((turn != 0) | (tilt != 0)))
        bad = (bad_index | bad_sign) & self._active  # (B,)
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigError(
                f"LowLevelEnv actions: agent {i} chose {a[i].tolist()}: the index must lie in "
                f"0..{int(count[i]) - 1} (its navigable locations), the signs in -1..1, "
                f"and STOP is (-1, 0, 0)"
            )
        return a

    def _move(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        index, turn, tilt = actions[:, 0], actions[:, 1], actions[:, 2]
        go = active & (index >= 0)  # (B,)
        pose = self._pose
        vp, h, e = pose // NUM_POSES, pose // NUM_ELEVATIONS % NUM_HEADINGS, pose % NUM_ELEVATIONS
        slot = self._slots[pose, index * go]  # (B,) candidate slot, or K: stay
        vp = self._ext_vp_flat[vp * self._k2 + slot]  # (B,) move first ...
        h = (h + turn) % NUM_HEADINGS  # ... then turn
        e = np.clip(e + tilt, 0, NUM_ELEVATIONS - 1)  # ... and tilt, clamped to +-30 deg
        self._pose = np.where(go, (vp * NUM_HEADINGS + h) * NUM_ELEVATIONS + e, pose)
        return go

    def navigable(self) -> dict[str, np.ndarray]:
        """The agents' current navigableLocations (the ``navigable_*`` observation keys)."""
        t, pose = self.tables, self._pose
        vp, h, e = pose // NUM_POSES, pose // NUM_ELEVATIONS % NUM_HEADINGS, pose % NUM_ELEVATIONS
        slot = self._slots[pose]  # (B, L)
        count = self._counts[pose]  # (B,)
        col = vp[:, None]  # (B, 1)
        return {
            "navigable_viewpoint": self._ext_vp[col, slot],  # (B, L) int64 global, [0] = itself, -1 pad
            "navigable_rel_heading": t.rel_heading[col, h[:, None], slot],  # (B, L) + is right
            "navigable_rel_elevation": t.rel_elevation[col, e[:, None], slot],  # (B, L)
            "navigable_distance": self._ext_dist[col, slot],  # (B, L) metres, 0 for itself
            "navigable_mask": np.arange(self._l) < count[:, None],  # (B, L) bool
            "navigable_count": count,  # (B,) int64, >= 1
        }

    def _build_obs(self) -> tuple[Obs, EnvState | None]:
        t, pose = self.tables, self._pose
        vp, h, e = pose // NUM_POSES, pose // NUM_ELEVATIONS % NUM_HEADINGS, pose % NUM_ELEVATIONS
        obs = self._common_obs(vp, h, e)
        obs.update(self.navigable())
        mask = obs["navigable_mask"]
        if not self.builders:
            return obs, None
        view = np.where(mask, obs["view_index"][:, None], -1)  # (B, L) all lie in the current view
        state = EnvState(t, vp, h, e, self.target_prefix, obs["navigable_viewpoint"], view,
                         obs["navigable_rel_heading"], obs["navigable_rel_elevation"], mask)
        return obs, state

    def actions_from_uniform(self, u: np.ndarray) -> np.ndarray:
        """(B, 3) uniforms -> STOP or (index, turn, tilt) drawn uniformly per component."""
        u = np.asarray(u)
        count = self._counts[self._pose]  # (B,)
        index = (u[:, 0] * (count + 1)).astype(np.int64) - 1  # (B,) -1 = STOP
        signs = (u[:, 1:] * 3).astype(np.int64) - 1  # (B, 2)
        signs[index == -1] = 0
        return np.concatenate([index[:, None], signs], axis=1)  # (B, 3)
