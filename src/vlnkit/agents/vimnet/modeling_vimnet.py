"""VIM-Net (Jia et al. 2022, "Vital information matching in vision-and-language navigation"): the model.

The follower (:class:`~vlnkit.agents.follower.Follower`) scores the K candidates and STOP as
usual. Beside it, each step:

1. the entity pointer names the sub-instruction being followed (:mod:`.entities`); its last
   landmark is the *next expected entity* and its direction words the expected turns;
2. the position is dead-reckoned from the last move (the chosen candidate's heading and
   distance), appended to the path since the last landmark;
3. V-mat scores the current panorama (``Psi_here``, the max over its 36 views) and every
   candidate's view (``Psi_k``) against the landmark; T-mat scores the memory image of the
   path (``phi_here``) and of the path extended by every candidate (``phi_k``) against the
   direction words; both controllers also read the decoder state h_{t-1};
4. when the landmark is reached (``Psi_here`` above ``advance_threshold``; ``phi_here`` for a
   sub-instruction without landmark; or ``max_segment_steps`` moves) the pointer moves to the
   next sub-instruction and the path memory restarts there;
5. ``val_k = lam * Psi_k + phi_k`` (STOP: the current place's, on the last sub-instruction) is
   added to the follower's scores with a learned weight (stage ``joint``), or alone makes the
   scores (stage ``matchers``, to pretrain the matchers with the imitation loss);
6. in greedy evaluation, self-tuning (:mod:`.selftune`) steps back when ``val`` of the moves
   stays low, restoring the decoder and matching state it had there, and chooses again.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import nn

from vlnkit.agents.encoders import OBJECT_DIM
from vlnkit.agents.follower.modeling_follower import Follower, FollowerState
from vlnkit.agents.policy import Batch, StepOutput
from vlnkit.agents.text import GLOVE_DIM, glove, phrase_vector
from vlnkit.agents.vimnet.configuration_vimnet import VimNetConfig
from vlnkit.agents.vimnet.entities import abstract_instruction
from vlnkit.agents.vimnet.selftune import SelfTuning, force_action
from vlnkit.agents.vimnet.signals import move_scores
from vlnkit.agents.vimnet.tmat import NUM_DIRECTIONS, TrajectoryMatcher, direction_vector, rasterize
from vlnkit.agents.vimnet.vmat import VisualMatcher
from vlnkit.errors import ConfigError

NEG_INF = float("-inf")
# What a step back restores: the decoder's state and the matching state the agent had at the place.
RESTORED = ("h", "c", "sub_index", "seg_points", "seg_valid", "seg_heading", "seg_steps", "pos")


@dataclass(kw_only=True)
class VimNetState(FollowerState):
    """The follower's state plus the entity pointer, the path memory and the self-tuning bookkeeping."""

    sub_index: torch.Tensor  # (B,) long, the sub-instruction being followed
    seg_points: torch.Tensor  # (B, P, 2) dead-reckoned (x, y) since the last landmark
    seg_valid: torch.Tensor  # (B, P) bool, a prefix
    seg_heading: torch.Tensor  # (B,) heading at the segment's start (the memory image's frame)
    seg_steps: torch.Tensor  # (B,) long, moves since the last landmark
    pos: torch.Tensor  # (B, 2) dead-reckoned position
    prev_moves: torch.Tensor  # (B, K', 2) displacement of each last-step candidate
    prev_scores: torch.Tensor  # (B, K') the step-back signal of each last-step candidate (signals.py)
    tuning: SelfTuning | None  # greedy evaluation with self-tuning only


@functools.lru_cache(maxsize=50_000)
def entity_rows(text: str, glove_threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sub-instruction: landmark vector (J, 50), has-landmark (J,), direction multi-hot (J, ND)."""
    subs = abstract_instruction(text, glove_threshold)
    vec = np.zeros((len(subs), GLOVE_DIM), dtype=np.float32)  # (J, 50)
    has = np.zeros(len(subs), dtype=bool)  # (J,)
    dirs = np.array([direction_vector(s.directions) for s in subs], dtype=np.float32)  # (J, ND)
    for j, sub in enumerate(subs):
        found = phrase_vector(sub.landmarks[-1], glove()) if sub.landmarks else None
        if found is not None:
            vec[j], has[j] = found, True
    return vec, has, dirs


def entity_arrays(texts: list[str], glove_threshold: float) -> dict[str, np.ndarray]:
    """The entity tensors of a batch of instructions.

    ``sub_landmark`` (B, J, 50), ``sub_has_landmark`` (B, J), ``sub_directions`` (B, J, ND),
    ``sub_count`` (B,).

    J is the batch's most sub-instructions; rows past an instruction's own count are zeros.
    """
    rows = [entity_rows(t, glove_threshold) for t in texts]
    j = max(len(r[1]) for r in rows)
    out = {"sub_landmark": np.zeros((len(rows), j, GLOVE_DIM), dtype=np.float32),
           "sub_has_landmark": np.zeros((len(rows), j), dtype=bool),
           "sub_directions": np.zeros((len(rows), j, NUM_DIRECTIONS), dtype=np.float32),
           "sub_count": np.array([len(r[1]) for r in rows], dtype=np.int64)}
    for b, (vec, has, dirs) in enumerate(rows):
        n = len(has)
        out["sub_landmark"][b, :n], out["sub_has_landmark"][b, :n] = vec, has
        out["sub_directions"][b, :n] = dirs
    return out


def _objects(obs: dict[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    """The pooled object features under ``key``, or zeros (no objects seen) when the env has none."""
    found = obs.get(key)
    return np.asarray(found, dtype=np.float32) if found is not None else np.zeros(shape, dtype=np.float32)


class VimNet(Follower):
    """VIM-Net as a :class:`~vlnkit.agents.policy.NavPolicy` (panoramic): the follower plus matching."""

    name = VimNetConfig.name
    action_space = "panoramic"
    config: VimNetConfig

    def __init__(self, config: VimNetConfig) -> None:
        super().__init__(config)
        h = config.hidden_size
        self.vmatcher = VisualMatcher(h)
        self.tmatcher = TrajectoryMatcher(h, config.raster_size)
        self.val_weight = nn.Parameter(torch.tensor(2.0))  # scale of val against the follower's scores
        self.stop_bias = nn.Parameter(torch.zeros(()))  # STOP's own score in the matchers stage

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """The follower's batch plus the keys VIM-Net reads.

        Adds ``heading`` (B,) float, ``candidate_rel_heading``/``candidate_distance`` (B, K),
        ``candidate_objects`` (B, K, OBJECT_DIM) and ``view_objects`` (B, 36, OBJECT_DIM)
        (zeros when the env has no object builder), and :func:`entity_arrays`' keys.
        """
        obs = observations
        batch = super().prepare(obs, device)
        b, k = np.asarray(obs["candidate_mask"]).shape
        extra = {
            "heading": np.asarray(obs["heading"], dtype=np.float32),
            "candidate_rel_heading": np.asarray(obs["candidate_rel_heading"], dtype=np.float32),
            "candidate_distance": np.asarray(obs["candidate_distance"], dtype=np.float32),
            "candidate_objects": _objects(obs, "candidate_object_features", (b, k, OBJECT_DIM)),
            "view_objects": _objects(obs, "view_object_features", (b, 36, OBJECT_DIM)),
            **entity_arrays(list(obs["instructions"]), self.config.glove_threshold),
        }
        batch.update({key: torch.from_numpy(v).to(device) for key, v in extra.items()})
        return batch

    def start(self, batch: Batch) -> VimNetState:
        """The follower's start plus an empty path memory at the origin, aiming at sub-instruction 0."""
        base = super().start(batch)
        b, p = batch["heading"].shape[0], self.config.max_segment_steps + 1
        dev = batch["heading"].device
        valid = torch.zeros(b, p, dtype=torch.bool, device=dev)
        valid[:, 0] = True
        tuning = SelfTuning(b) if self.config.self_tuning and not self.training else None
        return VimNetState(**vars(base), sub_index=torch.zeros(b, dtype=torch.long, device=dev),
                           seg_points=torch.zeros(b, p, 2, device=dev), seg_valid=valid,
                           seg_heading=batch["heading"].clone(),
                           seg_steps=torch.zeros(b, dtype=torch.long, device=dev),
                           pos=torch.zeros(b, 2, device=dev), prev_moves=torch.zeros(b, 1, 2, device=dev),
                           prev_scores=torch.zeros(b, 1, device=dev), tuning=tuning)

    # ------------------------------------------------------------------ the path memory

    def _arrive(self, batch: Batch, state: VimNetState) -> tuple[VimNetState, torch.Tensor, torch.Tensor]:
        """Dead-reckon the last move into the path memory; (state, moved (B,), taken score (B,))."""
        hit = (state.prev_viewpoints == batch["viewpoint"][:, None]) & (state.prev_viewpoints >= 0)  # (B, K')
        moved = hit.any(1) & (batch["step"] > 0)  # (B,)
        w = hit.to(state.pos.dtype)  # (B, K')
        pos = state.pos + (w[..., None] * state.prev_moves).sum(1)  # (B, 2)
        score = (w * state.prev_scores).sum(1)  # (B,)
        slot = state.seg_steps.clamp(max=state.seg_points.shape[1] - 2) + 1  # (B,) next free point
        put = nn.functional.one_hot(slot, state.seg_points.shape[1]).bool() & moved[:, None]  # (B, P)
        points = torch.where(put[..., None], pos[:, None], state.seg_points)  # (B, P, 2)
        new = replace(state, pos=pos, seg_points=points, seg_valid=state.seg_valid | put,
                      seg_steps=state.seg_steps + moved.long())
        return new, moved, score

    def _restart(self, state: VimNetState, reached: torch.Tensor, heading: torch.Tensor) -> VimNetState:
        """Restart the path memory at the current position for agents that ``reached`` (B,) a landmark."""
        r = reached[:, None]  # (B, 1)
        first = torch.zeros_like(state.seg_valid)
        first[:, 0] = True
        return replace(
            state, seg_points=torch.where(r[..., None], state.pos[:, None].expand_as(state.seg_points),
                                          state.seg_points),
            seg_valid=torch.where(r, first, state.seg_valid),
            seg_heading=torch.where(reached, heading, state.seg_heading),
            seg_steps=torch.where(reached, torch.zeros_like(state.seg_steps), state.seg_steps),
            sub_index=torch.where(reached, state.sub_index + 1, state.sub_index))

    def _images(self, state: VimNetState, moves: torch.Tensor | None) -> torch.Tensor:
        """(B, N, 2, S, S) memory images of the path (moves None: N = 1) or of it extended by moves."""
        pts, ok = state.seg_points, state.seg_valid  # (B, P, 2), (B, P)
        b, p = ok.shape
        last = ok.sum(1) - 1  # (B,)
        if moves is None:
            return rasterize(pts, ok, state.seg_heading, self.config.raster_size,
                             self.config.min_half_extent)[:, None]
        n = moves.shape[1]
        tip = state.pos[:, None] + moves  # (B, N, 2)
        ext = torch.cat([pts, pts[:, :1]], 1)[:, None].repeat(1, n, 1, 1)  # (B, N, P+1, 2)
        slot = nn.functional.one_hot(last + 1, p + 1).bool()[:, None, :, None]  # (B, 1, P+1, 1)
        ext = torch.where(slot, tip[:, :, None], ext)  # (B, N, P+1, 2)
        ext_ok = torch.cat([ok, torch.zeros_like(ok[:, :1])], 1) | slot[:, 0, :, 0]  # (B, P+1)
        img = rasterize(ext.flatten(0, 1), ext_ok[:, None].expand(-1, n, -1).flatten(0, 1),
                        state.seg_heading[:, None].expand(-1, n).flatten(), self.config.raster_size,
                        self.config.min_half_extent)  # (B*N, 2, S, S)
        return img.view(b, n, *img.shape[1:])  # (B, N, 2, S, S)

    # ------------------------------------------------------------------ matching

    def _aim(self, batch: Batch, sub: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Landmark (B, 50), has-landmark, directions (B, ND), has-directions, is-last (B,) of ``sub``."""
        idx = sub.clamp(max=batch["sub_landmark"].shape[1] - 1)  # (B,)
        rows = torch.arange(idx.shape[0], device=idx.device)
        lm, has = batch["sub_landmark"][rows, idx], batch["sub_has_landmark"][rows, idx]  # (B, 50), (B,)
        dirs = batch["sub_directions"][rows, idx]  # (B, ND)
        last = idx >= batch["sub_count"] - 1  # (B,)
        return lm, has & self.config.vmat, dirs, (dirs.sum(-1) > 0) & self.config.tmat, last

    def _here(self, batch: Batch, state: VimNetState, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Psi_here and phi_here (B,) of the current place against the aimed sub-instruction."""
        lm, has_lm, dirs, has_dirs, _ = self._aim(batch, state.sub_index)
        zero = torch.zeros_like(batch["heading"])
        psi = self.vmatcher(batch["view_objects"], lm, has_lm, h).amax(-1) if self.config.vmat else zero
        phi = self.tmatcher(self._images(state, None), dirs, h)[:, 0] * has_dirs if self.config.tmat else zero
        return psi, phi

    def _advance(self, batch: Batch, state: VimNetState, psi: torch.Tensor, phi: torch.Tensor) -> VimNetState:
        """Move the pointer past a reached landmark (never past the last sub-instruction)."""
        _, has_lm, _, has_dirs, last = self._aim(batch, state.sub_index)
        thr = self.config.advance_threshold
        matched = torch.where(has_lm, psi > thr, has_dirs & (phi > thr))  # (B,)
        long_enough = state.seg_steps >= self.config.max_segment_steps  # (B,)
        reached = (matched | long_enough) & (state.seg_steps > 0) & ~last  # (B,)
        return self._restart(state, reached.detach(), batch["heading"])

    def _values(self, batch: Batch, state: VimNetState, h: torch.Tensor, psi_here: torch.Tensor,
                phi_here: torch.Tensor, moves: torch.Tensor) -> torch.Tensor:
        """(B, K+1) val = lam * Psi + phi of every candidate and (last) of STOP."""
        c = self.config
        lm, has_lm, dirs, has_dirs, last = self._aim(batch, state.sub_index)
        zero = torch.zeros_like(batch["candidate_distance"])
        psi = self.vmatcher(batch["candidate_objects"], lm, has_lm, h) if c.vmat else zero  # (B, K)
        phi = self.tmatcher(self._images(state, moves), dirs, h) * has_dirs[:, None] if c.tmat else zero
        stop = (c.lam * psi_here + phi_here) * last  # (B,)
        return torch.cat([c.lam * psi + phi, stop[:, None]], 1)  # (B, K+1)

    def _moves(self, batch: Batch) -> torch.Tensor:
        """(B, K, 2) world displacement of each candidate (heading clockwise from +y)."""
        a = batch["heading"][:, None] + batch["candidate_rel_heading"]  # (B, K)
        d = batch["candidate_distance"]  # (B, K)
        return torch.stack([d * torch.sin(a), d * torch.cos(a)], -1)  # (B, K, 2)

    # ------------------------------------------------------------------ the step

    def step(self, batch: Batch, state: FollowerState) -> StepOutput:
        """Follower scores combined with val = lam * Psi + phi; self-tuning in greedy evaluation."""
        if not isinstance(state, VimNetState):
            raise ConfigError(f"VimNet.step: expected the VimNetState of VimNet.start, got "
                              f"{type(state).__name__}")
        c = self.config
        h_prev = state.h  # (B, H) the controllers' h_{t-1}
        state, moved, taken = self._arrive(batch, state)
        if state.tuning is not None:
            state = self._restore(batch, state, moved, taken)
        psi_here, phi_here = self._here(batch, state, h_prev)
        state = self._advance(batch, state, psi_here, phi_here)
        moves = self._moves(batch)  # (B, K, 2)
        vals = self._values(batch, state, h_prev, psi_here, phi_here, moves)  # (B, K+1)
        before = state  # this place's input state: what a step back here restores
        out = super().step(batch, state)
        invalid = ~batch["action_mask"]  # (B, K+1)
        if c.stage == "matchers":
            stop = nn.functional.one_hot(torch.full_like(batch["step"], vals.shape[1] - 1), vals.shape[1])
            logits = (self.val_weight * vals + self.stop_bias * stop).masked_fill(invalid, NEG_INF)
        else:
            logits = out.logits + self.val_weight * vals  # (B, K+1), -inf stays -inf
        new = replace(out.state, sub_index=state.sub_index, seg_points=state.seg_points,
                      seg_valid=state.seg_valid, seg_heading=state.seg_heading, seg_steps=state.seg_steps,
                      pos=state.pos, prev_moves=moves, prev_scores=self._signal(batch, vals, logits),
                      tuning=state.tuning)
        if new.tuning is not None:
            logits = self._self_tune(batch, before, logits)
        return replace(out, logits=logits, state=new)

    # ------------------------------------------------------------------ self-tuning

    def _signal(self, batch: Batch, vals: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
        """(B, K) the configured step-back signal of every move (:mod:`.signals`), from val (B, K+1).

        With both matchers off val is zero, so the match-based signals read the agent's own
        move probabilities instead (the ``+selftune`` ablation on the follower's scores).
        """
        c = self.config
        scale = c.lam * c.vmat + c.tmat
        probs = torch.softmax(logits.detach(), -1)[:, :-1]  # (B, K)
        norm = vals[:, :-1].detach() / scale if scale > 0 else probs  # (B, K) in [0, 1]
        return move_scores(norm, logits.detach(), batch["action_mask"][:, :-1])[c.backtrack_signal]

    def _snapshot(self, state: VimNetState, b: int, viewpoint: int) -> dict[str, Any]:
        """Agent ``b``'s state at a place, as it chose there: decoder state h, c and the matching state."""
        return {"viewpoint": viewpoint, **{k: getattr(state, k)[b].clone() for k in RESTORED}}

    def _restore(self, batch: Batch, state: VimNetState, moved: torch.Tensor, taken: torch.Tensor
                 ) -> VimNetState:
        """Self-tuning on arrival: restore the state of a place stepped back to, or record a forward move.

        The decoder state is rolled back too, so the agent chooses again at the place as it did
        the first time (with the abandoned candidate masked), not as one that walked further.
        """
        tuning = state.tuning
        if tuning is None:
            return state
        vps = batch["viewpoint"].tolist()
        fields = {k: getattr(state, k).clone() for k in RESTORED}
        for b in np.flatnonzero(moved.cpu().numpy()).tolist():
            snap = tuning.arrived_back(b, vps[b])
            if snap is not None:
                for k, t in fields.items():
                    t[b] = snap[k]
            else:
                tuning.moved_forward(b, float(taken[b]), self.config.backtrack_threshold)
        return replace(state, **fields)

    def _self_tune(self, batch: Batch, state: VimNetState, logits: torch.Tensor) -> torch.Tensor:
        """Mask abandoned candidates; force the step back where the match stayed low."""
        tuning = state.tuning
        if tuning is None:
            return logits
        vps = batch["viewpoint"].cpu().numpy()
        cands = batch["candidate_viewpoint"].cpu().numpy()
        banned = torch.from_numpy(tuning.banned_mask(vps, cands)).to(logits.device)  # (B, K)
        logits = logits.masked_fill(torch.cat([banned, torch.zeros_like(banned[:, :1])], 1), NEG_INF)
        rows, slots = [], []
        done, steps = batch["done"].tolist(), batch["step"].tolist()
        # an agent that chooses STOP here is not sent back (unless backtrack_at_stop): it believes it arrived
        stops = (logits.argmax(-1) == logits.shape[1] - 1).tolist() if not self.config.backtrack_at_stop \
            else [False] * len(vps)
        for b in range(len(vps)):
            tuning.here[b] = self._snapshot(state, b, int(vps[b]))
            slot = None if done[b] or stops[b] else tuning.back_target(
                b, cands[b], self.config.backtrack_patience, self.config.max_backtracks)
            if slot is not None:
                tuning.step_back(b, int(steps[b]), int(vps[b]))
                rows.append(b)
                slots.append(slot)
        return force_action(logits, rows, slots)
