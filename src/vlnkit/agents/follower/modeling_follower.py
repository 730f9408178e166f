"""The EnvDrop-style follower (Tan et al. 2019, "Learning to Navigate Unseen Environments"): the model.

A Bi-LSTM encodes the instruction. Each step the decoder LSTM takes the previous action's
feature (the chosen candidate's features, as seen from the previous viewpoint) and the
36 views attended with the last hidden state; its new state attends over the instruction
(``h_tilde``), and each candidate - and STOP, a learned feature - is scored by the dot
product of projected ``h_tilde`` with its projected feature.

*Environmental dropout*: in training, the image/object channels of every view and candidate
of an agent are multiplied by one dropout mask, drawn at ``start`` and kept for the whole
episode, so the agent sees one consistently altered environment (the geometry channels are
never dropped, as EnvDrop keeps its angle features).

The previous action is recovered from the observations: the candidate of the last step whose
viewpoint is the agent's current one, so ``step`` needs no action argument.

*Objects* (``config.objects.enabled``, Ossandón 2023's OLC): the panorama's objects are reduced
(:class:`~vlnkit.agents.objects.recurrent.RecurrentOLC`), their summary optionally joins the
LSTM input (eq. 4.13), and each candidate is scored over ``[candidate feature; its attended
object context]`` (eq. 4.18; STOP's object context is zeros). The auxiliary object/room losses
come back as ``StepOutput.aux_loss``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import nn

from vlnkit.agents.encoders import FeatureConfig, instruction_arrays, target_inputs, to_batch, view_inputs
from vlnkit.agents.follower.configuration_follower import FollowerConfig
from vlnkit.agents.layers import InstructionEncoder, SoftDotAttention, word_embedding
from vlnkit.agents.objects.inputs import object_inputs
from vlnkit.agents.objects.recurrent import RecurrentOLC
from vlnkit.agents.policy import Batch, StepOutput
from vlnkit.agents.text import Vocabulary
from vlnkit.errors import ConfigError

NEG_INF = float("-inf")


def panoramic_inputs(obs: dict[str, Any], features: FeatureConfig) -> dict[str, np.ndarray]:
    """The panoramic observation's arrays, described in :meth:`Follower.prepare`."""
    mask = np.asarray(obs["candidate_mask"])  # (B, K)
    return {
        "view_features": view_inputs(obs, features),  # (B, 36, Dv)
        "candidate_features": target_inputs(obs, features, "candidate"),  # (B, K, Dc)
        "candidate_viewpoint": obs["candidate_viewpoint"],  # (B, K) -1 pad
        "action_mask": np.concatenate([mask, np.ones((len(mask), 1), dtype=bool)], axis=1),  # (B, K+1)
        "viewpoint": obs["viewpoint"], "step": obs["step"], "done": obs["done"],  # (B,) each
    }


def panoramic_to_env(actions: torch.Tensor, observations: dict[str, Any]) -> np.ndarray:
    """(B,) policy actions (candidate slot, K = STOP) -> (B,) env actions (STOP = -1)."""
    k = np.asarray(observations["candidate_mask"]).shape[1]
    a = actions.detach().cpu().numpy().astype(np.int64)  # (B,)
    return np.where(a == k, -1, a)  # (B,)


def panoramic_from_env(env_actions: np.ndarray, observations: dict[str, Any]) -> torch.Tensor:
    """(B,) env actions (candidate index or STOP = -1) -> (B,) long policy actions (STOP = K)."""
    k = np.asarray(observations["candidate_mask"]).shape[1]
    a = np.asarray(env_actions)
    if a.ndim != 1 or a.dtype.kind not in "iu" or ((a < -1) | (a >= k)).any():
        raise ConfigError(f"panoramic actions: expected (B,) integers in -1..{k - 1}, got {a.dtype} "
                          f"{a.shape} {a.tolist()!r:.120}")
    return torch.from_numpy(np.where(a < 0, k, a).astype(np.int64))  # (B,)


@dataclass
class FollowerState:
    """The decoder's recurrent state, the episode's dropout mask and the last step's candidates."""

    h: torch.Tensor  # (B, H)
    c: torch.Tensor  # (B, H)
    context: torch.Tensor  # (B, L, H) encoder states
    context_mask: torch.Tensor  # (B, L) bool real tokens
    drop_mask: torch.Tensor | None  # (B, 1, C) environmental dropout of the content channels
    prev_viewpoints: torch.Tensor  # (B, K') candidates of the last step, -1 pad
    prev_features: torch.Tensor  # (B, K', Dc) their (dropped) features
    object_weights: torch.Tensor | None = None  # (B, K, N) each candidate's weights over the objects (OLC)


class Follower(nn.Module):
    """The EnvDrop-style follower as a :class:`~vlnkit.agents.policy.NavPolicy` (panoramic)."""

    name = FollowerConfig.name  # the registry name, defined once by the config
    action_space = "panoramic"

    def __init__(self, config: FollowerConfig) -> None:
        super().__init__()
        if not config.text.vocabulary:
            raise ConfigError("FollowerConfig.text.vocabulary: expected the training split's words "
                              "(Vocabulary.build(texts).words), got an empty vocabulary")
        self.config = config
        self.vocab = Vocabulary(config.text.vocabulary)
        h, text, f = config.hidden_size, config.text, config.features
        emb = word_embedding(self.vocab, text.word_embedding_size, glove_init=text.glove_init,
                             freeze=text.freeze_embeddings)
        self.encoder = InstructionEncoder(emb, h, bidirectional=True, dropout=config.dropout)
        self.action_embedding = nn.Linear(f.target_dim, config.action_embedding_size)
        self.start_feature = nn.Parameter(torch.zeros(f.target_dim))  # (Dc,) "previous action" at step 0
        self.stop_feature = nn.Parameter(torch.zeros(f.target_dim))  # (Dc,) the STOP slot's feature
        self.view_attention = SoftDotAttention(h, f.view_dim, tilde=False)
        self.olc = RecurrentOLC(config.objects, h) if config.objects.enabled else None
        s = 0 if self.olc is None else self.olc.size  # object context joined to each candidate
        summary = s if self.olc is not None and config.objects.summary else 0
        self.lstm = nn.LSTMCell(config.action_embedding_size + f.view_dim + summary, h)
        self.text_attention = SoftDotAttention(h, h)
        self.query = nn.Linear(h, h)
        self.key = nn.Linear(f.target_dim + s, h)
        self.progress = nn.Linear(h, 1) if config.progress_head else None
        self.value = nn.Sequential(nn.Linear(h, h), nn.ReLU(), nn.Dropout(config.dropout),
                                   nn.Linear(h, 1)) if config.value_head else None
        self.future = nn.Linear(h, config.future_steps * h) if config.future_steps else None
        self.drop = nn.Dropout(config.dropout)
        if self.olc is not None:  # objects.zero_init: the object columns of lstm and key start at 0
            self.olc.init_paths(self.lstm, self.key)

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """The panoramic env's observation as tensors.

        Keys: ``instruction`` (B, L) long ids, ``instruction_length`` (B,) long,
        ``instruction_mask`` (B, L) bool, ``view_features`` (B, 36, view_dim) float,
        ``candidate_features`` (B, K, target_dim) float (zeros on padding),
        ``candidate_viewpoint`` (B, K) long (-1 pad), ``action_mask`` (B, K + 1) bool (STOP
        last, always valid), ``viewpoint``, ``step`` (B,) long, ``done`` (B,) bool; with
        objects on, also :func:`~vlnkit.agents.objects.inputs.object_inputs`' keys,
        ``candidate_rel_heading`` / ``candidate_rel_elevation`` (B, K) and ``room_label`` (B,)
        when the observation has it.
        """
        obs = observations
        text = instruction_arrays(self.vocab, obs["instructions"], self.config.text.max_instruction_length)
        arrays = {**text, **panoramic_inputs(obs, self.config.features)}
        if self.olc is not None:
            arrays.update(object_inputs(obs, self.config.objects),
                          candidate_rel_heading=obs["candidate_rel_heading"],
                          candidate_rel_elevation=obs["candidate_rel_elevation"])
            if "room_label" in obs:
                arrays["room_label"] = obs["room_label"]
        return to_batch(arrays, device)

    def start(self, batch: Batch) -> FollowerState:
        """Encode the instructions and draw the episode's environmental dropout mask."""
        context, h, c = self.encoder(batch["instruction"], batch["instruction_length"])  # (B, L, H), (B, H)
        b, dc = h.shape[0], self.config.features.target_dim
        prev_vp = torch.full((b, 1), -1, dtype=torch.long, device=h.device)  # (B, 1)
        return FollowerState(h, c, context, batch["instruction_mask"], self._drop_mask(b, h.device),
                             prev_vp, h.new_zeros(b, 1, dc))

    def _drop_mask(self, b: int, device: torch.device) -> torch.Tensor | None:
        """(B, 1, C) scaled keep-mask of the content channels, or None when nothing is dropped."""
        p, c = self.config.feature_dropout, self.config.features.content_dim
        if not self.training or p == 0.0 or c == 0:
            return None
        return (torch.rand(b, 1, c, device=device) >= p).float() / (1.0 - p)  # (B, 1, C)

    def _drop_env(self, x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """``x`` (B, N, D) with its first C (content) channels multiplied by the episode's mask."""
        if mask is None:
            return x
        c = mask.shape[-1]
        return torch.cat([x[..., :c] * mask, x[..., c:]], dim=-1)  # (B, N, D)

    def previous_features(self, batch: Batch, state: FollowerState) -> torch.Tensor:
        """(B, Dc) the feature of the candidate moved to at the last step (start feature at first)."""
        hit = (state.prev_viewpoints == batch["viewpoint"][:, None]) & (state.prev_viewpoints >= 0)  # (B, K')
        taken = (hit.unsqueeze(-1).to(state.prev_features.dtype) * state.prev_features).sum(1)  # (B, Dc)
        moved = hit.any(dim=1) & (batch["step"] > 0)  # (B,)
        return torch.where(moved[:, None], taken, self.start_feature.expand_as(taken))  # (B, Dc)

    def step(self, batch: Batch, state: FollowerState) -> StepOutput:
        """Scores of the K candidates and STOP; progress/value/future outputs when configured."""
        views = self._drop_env(batch["view_features"], state.drop_mask)  # (B, 36, Dv)
        cands = self._drop_env(batch["candidate_features"], state.drop_mask)  # (B, K, Dc)
        prev = torch.tanh(self.action_embedding(self.previous_features(batch, state)))  # (B, A)
        attended, _ = self.view_attention(self.drop(state.h), views)  # (B, Dv)
        objs = None if self.olc is None else self.olc.dropped(self.olc.reduce(batch), self.drop)
        summary = None if objs is None or self.olc is None else self.olc.summary(objs)  # (B, S)
        parts = [self.drop(prev), attended] + ([] if summary is None else [summary])
        h, c = self.lstm(torch.cat(parts, dim=-1), (state.h, state.c))  # (B, H) each
        h_tilde, _ = self.text_attention(self.drop(h), state.context, state.context_mask)  # (B, H)
        h_tilde = self.drop(h_tilde)  # (B, H)
        stop = self.stop_feature.expand(cands.shape[0], 1, -1)  # (B, 1, Dc)
        slots, weights = torch.cat([cands, stop], dim=1), None  # (B, K+1, Dc)
        if objs is not None and self.olc is not None:
            context, weights = self.olc.candidates(objs, batch, h_tilde)  # (B, K, S), (B, K, N)
            context = torch.cat([context, context.new_zeros(context.shape[0], 1, context.shape[2])], 1)
            slots = torch.cat([slots, context], dim=-1)  # (B, K+1, Dc + S)
        keys = self.key(slots)  # (B, K+1, H)
        invalid = ~batch["action_mask"]  # (B, K+1)
        logits = (keys @ self.query(h_tilde).unsqueeze(-1)).squeeze(-1)  # (B, K+1)
        logits = logits.masked_fill(invalid, NEG_INF)  # (B, K+1)
        new = replace(state, h=h, c=c, prev_viewpoints=batch["candidate_viewpoint"], prev_features=cands,
                      object_weights=weights)
        aux = None  # (B,) auxiliary object/room losses, in training only
        if objs is not None and self.olc is not None and self.training:
            aux = self.olc.aux_loss(objs, batch)
        return StepOutput(logits=logits, state=new, progress=self._progress(h_tilde),
                          value=None if self.value is None else self.value(h_tilde).squeeze(-1),
                          future_logits=self._future(h_tilde, keys, invalid), aux_loss=aux)

    def _progress(self, h_tilde: torch.Tensor) -> torch.Tensor | None:
        """(B,) progress estimate in [0, 1], when the head is on."""
        return None if self.progress is None else torch.sigmoid(self.progress(h_tilde)).squeeze(-1)

    def _future(self, h_tilde: torch.Tensor, keys: torch.Tensor, invalid: torch.Tensor
                ) -> torch.Tensor | None:
        """(B, k, K+1) scores of the current slots for each of the next k actions, when the head is on."""
        if self.future is None:
            return None
        queries = self.future(h_tilde).view(h_tilde.shape[0], self.config.future_steps, -1)  # (B, k, H)
        return (queries @ keys.transpose(1, 2)).masked_fill(invalid[:, None, :], NEG_INF)  # (B, k, K+1)

    def to_env(self, actions: torch.Tensor, observations: dict[str, Any]) -> np.ndarray:
        """(B,) policy actions -> (B,) env actions (candidate index, STOP = -1)."""
        return panoramic_to_env(actions, observations)

    def from_env(self, env_actions: np.ndarray, observations: dict[str, Any]) -> torch.Tensor:
        """(B,) env actions (e.g. the teacher's) -> (B,) long policy actions (STOP = K)."""
        return panoramic_from_env(env_actions, observations)
