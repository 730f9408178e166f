"""The panoramic action space: move to one of the neighbouring viewpoints, or STOP."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from vlnkit.envs.base import BatchedNavEnv, EnvState, Obs, view_angles
from vlnkit.envs.geometry import ELEVATIONS, HEADINGS, NUM_ELEVATIONS, NUM_HEADINGS
from vlnkit.errors import ConfigError

_LEVEL = 1


def _row_dtype(k: int) -> np.dtype:
    """One observation row per (viewpoint, heading): every key an agent there observes."""
    i8, f8 = np.int64, np.float64
    return np.dtype([
        ("scan", i8), ("viewpoint", i8), ("heading_index", i8), ("view_index", i8),
        ("heading", f8), ("elevation", f8), ("candidate_count", i8),
        ("candidate_viewpoint", i8, (k,)), ("candidate_view_index", i8, (k,)),
        ("candidate_rel_heading", f8, (k,)), ("candidate_rel_elevation", f8, (k,)),
        ("candidate_distance", f8, (k,)), ("candidate_mask", np.bool_, (k,)),
    ], align=True)  # aligned, so every field view has strides that are multiples of its item


class PanoramicEnv(BatchedNavEnv):
    """Action (B,) int: a candidate index in [0, candidate_count) or ``STOP`` (-1).

    Moving to a candidate puts the agent there facing the heading of the view that sees the
    candidate, camera level. Observations add, relative to the agent's heading (K = max degree):
    ``candidate_viewpoint`` (B, K) int64 global index (-1 pad), ``candidate_view_index``
    (B, K) int64 (-1 pad), ``candidate_rel_heading`` (B, K) in [-pi, pi) (+ is right),
    ``candidate_rel_elevation`` (B, K), ``candidate_distance`` (B, K) metres,
    ``candidate_mask`` (B, K) bool, ``candidate_count`` (B,) int64.

    Everything an observation needs is packed per (viewpoint, heading) into one structured
    table (about 600 bytes x 12 per viewpoint), so building it is one row gather; the arrays
    are field views of that gathered (B,) record array (fresh on every call).
    """

    STOP: ClassVar[int] = -1
    target_prefix: ClassVar[str] = "candidate"
    default_max_steps: ClassVar[int] = 30

    def _allocate(self) -> None:
        super()._allocate()
        t = self.tables
        v, k = t.num_viewpoints, t.max_candidates
        self._k = k
        vp = np.repeat(np.arange(v), NUM_HEADINGS)  # (V*12,) viewpoint of each (vp, heading) row
        head = np.tile(np.arange(NUM_HEADINGS), v)  # (V*12,)
        table = np.zeros(v * NUM_HEADINGS, dtype=_row_dtype(k))  # (V*12,) one row per (vp, heading)
        table["scan"], table["viewpoint"], table["heading_index"] = t.vp_scan[vp], vp, head
        table["view_index"] = NUM_HEADINGS * _LEVEL + head
        table["heading"], table["elevation"] = HEADINGS[head], ELEVATIONS[_LEVEL]
        table["candidate_viewpoint"] = t.cand_viewpoint[vp]
        table["candidate_view_index"] = t.cand_view[vp]
        table["candidate_rel_heading"] = t.rel_heading[:, :, :k].reshape(v * NUM_HEADINGS, k)
        table["candidate_rel_elevation"] = t.rel_elevation[vp, _LEVEL, :k]
        table["candidate_distance"] = t.cand_distance[vp]
        table["candidate_mask"] = t.cand_viewpoint[vp] >= 0
        table["candidate_count"] = t.cand_count[vp]
        self._table = table
        nxt = (t.cand_viewpoint * NUM_HEADINGS + t.cand_view % NUM_HEADINGS) * NUM_ELEVATIONS + _LEVEL
        self._next_pose = np.where(t.cand_viewpoint >= 0, nxt, -1)[vp].ravel()  # (V*12*K,)
        count1 = (t.cand_count + 1).astype(np.uint64)  # (V,)
        self._pose_count1 = np.repeat(count1, NUM_HEADINGS * NUM_ELEVATIONS)  # (V*36,) uint64
        self._count1 = np.ones(self.batch_size, dtype=np.uint64)  # (B,) candidates + 1 per agent

    def _on_begin(self, idx: np.ndarray) -> None:
        self._count1[idx] = self._pose_count1[self._pose[idx]]

    def _check_actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.batch_size,) or a.dtype.kind not in "iu":
            raise ConfigError(
                f"PanoramicEnv actions: expected ({self.batch_size},) integers (candidate index or "
                f"STOP=-1), got {a.dtype} array of shape {a.shape}"
            )
        a = a.astype(np.int64, copy=False)
        # -1 <= a < count  <=>  0 <= a + 1 < count + 1, one unsigned comparison.
        bad = ((a + 1).view(np.uint64) >= self._count1) & self._active  # (B,)
        if bad.any():
            b = int(np.argmax(bad))
            count = int(self._count1[b]) - 1
            raise ConfigError(
                f"PanoramicEnv actions: agent {b} chose {int(a[b])}, but it has {count} "
                f"candidates (valid: 0..{count - 1} or STOP=-1)"
            )
        return a

    def _move(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        move = active & (actions >= 0)  # (B,)
        row = self._pose // NUM_ELEVATIONS * self._k + actions * move  # (B,) flat candidate slot
        self._pose = np.where(move, self._next_pose[row], self._pose)
        self._count1 = self._pose_count1[self._pose]
        return move

    def _build_obs(self) -> tuple[Obs, EnvState | None]:
        rows = self._table.take(self._pose // NUM_ELEVATIONS)  # (B,) structured, one per agent
        obs: Obs = {
            "scan": rows["scan"],  # (B,) int64 index into tables.scans
            "viewpoint": rows["viewpoint"],  # (B,) int64 global viewpoint index
            "heading": rows["heading"],  # (B,) float64 radians, k * pi/6
            "elevation": rows["elevation"],  # (B,) float64, always 0 here
            "view_index": rows["view_index"],  # (B,) int64 12..23
            "step": self._t.copy(),  # (B,) int64 actions taken
            "done": ~self._active,  # (B,) bool
            "view_angles": view_angles(rows["heading_index"]),  # (B, 36, 2)
            "instructions": self._instr.tolist(),  # list of B str
            "instr_ids": self._ids.tolist(),  # list of B str
            "candidate_viewpoint": rows["candidate_viewpoint"],  # (B, K) int64 global index, -1 pad
            "candidate_view_index": rows["candidate_view_index"],  # (B, K) int64 view 0..35, -1 pad
            "candidate_rel_heading": rows["candidate_rel_heading"],  # (B, K) float64 [-pi, pi), + right
            "candidate_rel_elevation": rows["candidate_rel_elevation"],  # (B, K) float64
            "candidate_distance": rows["candidate_distance"],  # (B, K) float64 metres
            "candidate_mask": rows["candidate_mask"],  # (B, K) bool
            "candidate_count": rows["candidate_count"],  # (B,) int64
        }
        if not self.builders:
            return obs, None
        state = EnvState(
            self.tables, obs["viewpoint"], rows["heading_index"], np.full(self.batch_size, _LEVEL),
            self.target_prefix, obs["candidate_viewpoint"], obs["candidate_view_index"],
            obs["candidate_rel_heading"], obs["candidate_rel_elevation"], obs["candidate_mask"],
        )
        return obs, state

    def actions_from_uniform(self, u: np.ndarray) -> np.ndarray:
        """(B, 3) uniforms -> STOP or a candidate, uniformly among the count + 1 choices."""
        return (np.asarray(u)[:, 0] * self._count1).astype(np.int64) - 1
