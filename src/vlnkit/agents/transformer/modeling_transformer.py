"""A cross-modal transformer agent in the manner of RecBERT (Hong et al. 2021) and HAMT (Chen et al. 2021).

The instruction is encoded once per episode (``start``) by a BERT encoder - the offline
all-MiniLM-L6-v2 with its WordPiece tokenizer, a BERT folder or hub name, or a BERT trained
from scratch over the run's vocabulary - and projected to ``hidden_size``; every step reuses
that encoding, kept in the state.

Each step builds one token sequence, ``[head | history | candidates | STOP | 36 views]`` (with
``panorama="keys"`` the views are left out of it and only attended to, keys of every layer's
self-attention that the layers do not update: about 3x cheaper per step):

- a view token is ``LN(W_c content + W_g angles + type)``: its image/object/room channels and its
  heading/elevation encoding (the ``[sin h, cos h, sin e, cos e]`` channels of
  :mod:`vlnkit.agents.encoders`) embedded apart and summed with a type embedding (navigable
  candidate / non-navigable view / STOP / history);
- a candidate token is the same over the candidate's features (its distance beside its angles);
- history (``"hamt"``): a start token, then one token per past step: the chosen candidate's
  token + the mean of that step's view tokens + a step embedding; the head is a learned token;
- history (``"recurrent"``): no history tokens; the head is the state token, initialised from
  the mean of the instruction's states and replaced each step by its own output (RecBERT).

The cross-modal layers run self-attention over the sequence (padded candidates masked), then
attention over the instruction, then a feed-forward block. Each candidate's and STOP's output
is scored by a small MLP; the head's output feeds the optional progress and value heads. The
previous action is recovered from the observations (the last step's candidate whose viewpoint
is the current one), as the follower does, so ``step`` needs no action argument.

*Objects* (``config.objects.enabled``): the panorama's objects become tokens
(:class:`~vlnkit.agents.objects.tokens.ObjectTokens`) appended to the sequence, updated by
every layer like the views; their auxiliary object/room losses come back as
``StepOutput.aux_loss`` in training.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from vlnkit.agents.encoders import instruction_arrays, to_batch
from vlnkit.agents.follower.modeling_follower import panoramic_from_env, panoramic_inputs, panoramic_to_env
from vlnkit.agents.layers import word_embedding
from vlnkit.agents.objects.inputs import object_inputs
from vlnkit.agents.objects.tokens import ObjectTokens
from vlnkit.agents.policy import Batch, StepOutput
from vlnkit.agents.text import Vocabulary
from vlnkit.agents.transformer.bert import (
    BertEncoder,
    BertLayer,
    BertSizes,
    KeysValues,
    load_bert,
    minilm_folder,
    model_folder,
)
from vlnkit.agents.transformer.configuration_transformer import TransformerConfig
from vlnkit.agents.transformer.wordpiece import WordPiece
from vlnkit.errors import ConfigError

NEG_INF = float("-inf")
CANDIDATE, VIEW, STOP, HISTORY = range(4)  # token types


@dataclass
class TransformerState:
    """The episode's encoded instruction, the history so far and the last step's candidates."""

    text: torch.Tensor  # (B, L, H) instruction states, encoded once at ``start``
    text_mask: torch.Tensor  # (B, L) bool real tokens
    history: torch.Tensor  # (B, T, H) hamt: start + one token per past step; recurrent: (B, 1, H) state
    prev_viewpoints: torch.Tensor  # (B, K') candidates of the last step, -1 pad
    prev_candidates: torch.Tensor  # (B, K', H) their tokens
    prev_panorama: torch.Tensor  # (B, H) mean of the last step's view tokens
    steps: int = 0  # steps taken so far
    text_kv: tuple[KeysValues, ...] = ()  # per cross-modal layer: the instruction's keys and values


def text_encoder(config: TransformerConfig) -> tuple[BertEncoder, WordPiece | None, Vocabulary | None]:
    """The language encoder of ``config`` and its tokenizer (WordPiece, or the run's vocabulary)."""
    if config.text_init == "minilm":
        model, pieces = load_bert(minilm_folder(), config.dropout)
        return model, pieces, None
    if config.text_init == "pretrained":
        model, pieces = load_bert(model_folder(config.text_model), config.dropout)
        return model, pieces, None
    if not config.text.vocabulary:
        raise ConfigError("TransformerConfig.text.vocabulary: expected the training split's words for "
                          "text_init 'scratch' (Vocabulary.build(texts).words), got an empty vocabulary")
    vocab, text, h = Vocabulary(config.text.vocabulary), config.text, config.hidden_size
    emb = word_embedding(vocab, text.word_embedding_size, glove_init=text.glove_init,
                         freeze=text.freeze_embeddings)
    words = nn.Sequential(emb, nn.Linear(text.word_embedding_size, h))
    sizes = BertSizes(len(vocab), h, config.text_layers, config.heads, config.intermediate_size,
                      max_positions=text.max_instruction_length, dropout=config.dropout)
    return BertEncoder(sizes, words), None, vocab


class TokenEmbedding(nn.Module):
    """``LN(W_c content + W_g geometry + type)`` of view or candidate feature rows."""

    def __init__(self, content: int, geometry: int, hidden: int) -> None:
        super().__init__()
        self.content_dim = content
        self.content = nn.Linear(content, hidden) if content else None
        self.geometry = nn.Linear(geometry, hidden)

    def forward(self, x: torch.Tensor, kind: torch.Tensor) -> torch.Tensor:
        """x (B, N, C + G), kind (H,) type embedding -> (B, N, H) before the norm."""
        out = self.geometry(x[..., self.content_dim :]) + kind  # (B, N, H)
        if self.content is not None:
            out = out + self.content(x[..., : self.content_dim])  # (B, N, H)
        return out


class TransformerAgent(nn.Module):
    """The cross-modal transformer as a :class:`~vlnkit.agents.policy.NavPolicy` (panoramic)."""

    name = TransformerConfig.name  # the registry name, defined once by the config
    action_space = "panoramic"

    def __init__(self, config: TransformerConfig) -> None:
        super().__init__()
        self.config = config
        self.text_encoder, self.pieces, self.vocab = text_encoder(config)
        if config.freeze_text:
            self.text_encoder.requires_grad_(False)
        elif config.text_frozen_layers:
            self.text_encoder.freeze_bottom(config.text_frozen_layers)
        h, f = config.hidden_size, config.features
        text_dim = self.text_encoder.sizes.hidden_size
        self.text_proj = nn.Linear(text_dim, h) if text_dim != h else nn.Identity()
        geometry = f.view_dim - f.content_dim
        self.views = TokenEmbedding(f.content_dim, geometry, h)
        self.candidates = TokenEmbedding(f.content_dim, geometry + 1, h)  # + distance
        self.types = nn.Embedding(4, h)
        self.norm = nn.LayerNorm(h, eps=1e-12)
        self.stop_token = nn.Parameter(torch.zeros(h))  # (H,)
        self.head_token = nn.Parameter(torch.zeros(h))  # (H,) hamt's head; recurrent's start offset
        self.history_start = nn.Parameter(torch.zeros(h))  # (H,)
        self.step_embedding = nn.Embedding(config.max_history + 1, h)
        self.history_norm = nn.LayerNorm(h, eps=1e-12)
        sizes = BertSizes(1, h, config.layers, config.heads, config.intermediate_size, dropout=config.dropout)
        self.layers = nn.ModuleList(BertLayer(sizes, cross=True) for _ in range(config.layers))
        self.score = nn.Sequential(nn.Linear(h, h), nn.GELU(), nn.LayerNorm(h, eps=1e-12), nn.Linear(h, 1))
        self.progress = nn.Linear(h, 1) if config.progress_head else None
        self.value = nn.Sequential(nn.Linear(h, h), nn.GELU(), nn.Linear(h, 1)) if config.value_head else None
        self.future = nn.Linear(h, config.future_steps * h) if config.future_steps else None
        self.drop = nn.Dropout(config.dropout)
        self.object_tokens = ObjectTokens(config.objects, h) if config.objects.enabled else None

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """The panoramic env's observation as tensors.

        Keys: ``instruction`` (B, L) long ids (WordPiece ``[CLS] .. [SEP]`` or the run's vocabulary),
        ``instruction_mask`` (B, L) bool, ``instruction_length`` (B,) long, and the follower's
        panoramic keys: ``view_features`` (B, 36, view_dim), ``candidate_features`` (B, K,
        target_dim), ``candidate_viewpoint`` (B, K) long (-1 pad), ``action_mask`` (B, K + 1) bool
        (STOP last), ``viewpoint``, ``step`` (B,) long, ``done`` (B,) bool; with objects on,
        :func:`~vlnkit.agents.objects.inputs.object_inputs`' keys and ``room_label`` when present.
        """
        texts, length = observations["instructions"], self.config.text.max_instruction_length
        if self.pieces is not None:
            ids, lengths = self.pieces.encode_batch(texts, length)  # (B, L), (B,)
            text = {"instruction": ids, "instruction_length": lengths,
                    "instruction_mask": np.arange(ids.shape[1]) < lengths[:, None]}
        elif self.vocab is not None:
            text = instruction_arrays(self.vocab, texts, length)
        else:  # text_encoder always builds one of the two
            raise ConfigError("TransformerAgent: no tokenizer was built")
        arrays = {**text, **panoramic_inputs(observations, self.config.features)}
        if self.object_tokens is not None:
            arrays.update(object_inputs(observations, self.config.objects))
            if "room_label" in observations:
                arrays["room_label"] = observations["room_label"]
        return to_batch(arrays, device)

    def autocast(self, device: torch.device) -> torch.autocast:
        """``torch.autocast`` in bfloat16 where ``config.precision`` asks for it (else a no-op)."""
        return torch.autocast(device.type, dtype=torch.bfloat16, enabled=self.config.precision == "bfloat16")

    def encode_text(self, ids: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """ids (B, L), mask (B, L) -> (B, L, H) float32 instruction states (no gradients when frozen)."""
        with self.autocast(ids.device):
            with torch.set_grad_enabled(torch.is_grad_enabled() and not self.config.freeze_text):
                states = self.text_encoder(ids, mask)  # (B, L, D)
            return self.drop(self.text_proj(states)).float()  # (B, L, H)

    def start(self, batch: Batch) -> TransformerState:
        """Encode the instructions once for the episode; the empty history."""
        mask = batch["instruction_mask"]  # (B, L)
        text = self.encode_text(batch["instruction"], mask)  # (B, L, H)
        b, h = text.shape[0], self.config.hidden_size
        if self.config.history == "recurrent":
            mean = (text * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1)  # (B, H)
            history = (mean + self.head_token)[:, None]  # (B, 1, H)
        else:
            history = self.history_norm(self.history_start + self.step_embedding.weight[0]
                                        + self.types.weight[HISTORY]).expand(b, 1, h)  # (B, 1, H)
        prev_vp = torch.full((b, 1), -1, dtype=torch.long, device=text.device)  # (B, 1)
        layers = cast(list[BertLayer], list(self.layers))
        with self.autocast(text.device):
            kv = tuple(layer.context_keys_values(text) for layer in layers)  # (B, heads, L, d) pairs
        return TransformerState(text, mask, history, prev_vp, text.new_zeros(b, 1, h), text.new_zeros(b, h),
                                text_kv=kv)

    def _tokens(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Candidate tokens (B, K, H) and view tokens (B, 36, H)."""
        cands = self.candidates(batch["candidate_features"], self.types.weight[CANDIDATE])  # (B, K, H)
        views = self.views(batch["view_features"], self.types.weight[VIEW])  # (B, 36, H)
        return self.drop(self.norm(cands)), self.drop(self.norm(views))

    def _history(self, batch: Batch, state: TransformerState) -> torch.Tensor:
        """(B, T, H) hamt history with the last step's token appended (after the first step)."""
        if self.config.history == "recurrent" or state.steps == 0:
            return state.history
        hit = (state.prev_viewpoints == batch["viewpoint"][:, None]) & (state.prev_viewpoints >= 0)  # (B, K')
        taken = (hit.unsqueeze(-1).to(state.prev_candidates.dtype) * state.prev_candidates).sum(1)  # (B, H)
        step = self.step_embedding.weight[min(state.steps, self.config.max_history)]  # (H,)
        token = self.history_norm(taken + state.prev_panorama + step + self.types.weight[HISTORY])  # (B, H)
        return torch.cat([state.history, token[:, None]], dim=1)  # (B, T, H)

    def step(self, batch: Batch, state: TransformerState) -> StepOutput:
        """Scores of the K candidates and STOP; progress/value outputs when configured."""
        cands, views = self._tokens(batch)  # (B, K, H), (B, 36, H)
        history = self._history(batch, state)  # (B, T, H)
        b, k = cands.shape[:2]
        stop = self.norm(self.stop_token + self.types.weight[STOP]).expand(b, 1, -1)  # (B, 1, H)
        if self.config.history == "recurrent":
            context = history  # (B, 1, H) the state token is the head
        else:
            head = self.norm(self.head_token + self.types.weight[HISTORY]).expand(b, 1, -1)  # (B, 1, H)
            context = torch.cat([head, history], dim=1)  # (B, 1 + T, H)
        keys_only = self.config.panorama == "keys"
        parts = [context, cands, stop] if keys_only else [context, cands, stop, views]
        objects, object_mask = (None, None) if self.object_tokens is None else self.object_tokens(batch)
        if objects is not None:
            parts.append(self.drop(objects))  # (B, n, H) object tokens, last
        x = torch.cat(parts, dim=1)  # (B, N, H)
        real = torch.ones(b, x.shape[1], dtype=torch.bool, device=x.device)  # (B, N)
        n0 = context.shape[1]
        real[:, n0 : n0 + k] = batch["action_mask"][:, :k]  # padded candidates are no keys
        if object_mask is not None:
            real[:, x.shape[1] - object_mask.shape[1] :] = object_mask  # padded objects are no keys
        cached = state.text_kv or (None,) * len(self.layers)  # a state built by hand may have no cache
        with self.autocast(x.device):
            for layer, kv in zip(self.layers, cached, strict=True):
                x = layer(x, real, state.text, state.text_mask, views if keys_only else None, kv)  # (B, N, H)
        x = x.float()  # (B, N, H) the heads run in float32
        logits = self.score(x[:, n0 : n0 + k + 1]).squeeze(-1)  # (B, K+1) candidates, then STOP
        logits = logits.masked_fill(~batch["action_mask"], NEG_INF)  # (B, K+1)
        head_out = x[:, 0]  # (B, H)
        new = TransformerState(state.text, state.text_mask,
                               head_out[:, None] if self.config.history == "recurrent" else history,
                               batch["candidate_viewpoint"], cands, views.mean(1), state.steps + 1,
                               state.text_kv)
        aux = None  # (B,) object/room classification on the object tokens' outputs, in training
        if self.object_tokens is not None and object_mask is not None and self.training:
            aux = self.object_tokens.aux_loss(x[:, x.shape[1] - object_mask.shape[1] :], object_mask, batch)
        return StepOutput(logits=logits, state=new, progress=self._progress(head_out),
                          value=None if self.value is None else self.value(head_out).squeeze(-1),
                          future_logits=self._future(head_out, x[:, n0 : n0 + k + 1], batch["action_mask"]),
                          aux_loss=aux)

    def _progress(self, head: torch.Tensor) -> torch.Tensor | None:
        """(B,) progress estimate in [0, 1], when the head is on."""
        return None if self.progress is None else torch.sigmoid(self.progress(head)).squeeze(-1)

    def _future(self, head: torch.Tensor, slots: torch.Tensor, valid: torch.Tensor) -> torch.Tensor | None:
        """(B, k, K+1) scores of the current slots for each of the next k actions, when the head is on.

        head (B, H) the head token's output, slots (B, K+1, H) the candidates' and STOP's outputs,
        valid (B, K+1) the action mask (a slot invalid now scores -inf; the loss skips such targets).
        """
        if self.future is None:
            return None
        queries = self.future(head).view(head.shape[0], self.config.future_steps, -1)  # (B, k, H)
        scores = queries @ slots.transpose(1, 2) / slots.shape[-1] ** 0.5  # (B, k, K+1)
        return scores.masked_fill(~valid[:, None, :], NEG_INF)  # (B, k, K+1)

    def to_env(self, actions: torch.Tensor, observations: dict[str, Any]) -> np.ndarray:
        """(B,) policy actions -> (B,) env actions (candidate index, STOP = -1)."""
        return panoramic_to_env(actions, observations)

    def from_env(self, env_actions: np.ndarray, observations: dict[str, Any]) -> torch.Tensor:
        """(B,) env actions (e.g. the teacher's) -> (B,) long policy actions (STOP = K)."""
        return panoramic_from_env(env_actions, observations)
