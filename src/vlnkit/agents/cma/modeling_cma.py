"""VLN-CE's Cross-Modal Attention policy (Krantz et al. 2020, Sec. 4.2) and its seq2seq baseline.

CMA: GloVe-embedded instruction through a bidirectional LSTM; RGB (B, 1280, N) and depth
(B, C, M) cell grids projected per cell; a first GRU over the pooled visual state and the
previous action; attention over the instruction from the first GRU's state; separate RGB and
depth spatial attention from the attended instruction; a second GRU over everything; an action
head of I x 4 logits (INTUIT-VLNCE's intuition heads: the current action and I - 1 future ones)
and a progress monitor. Seq2Seq-CE: the instruction LSTM's last state, pooled RGB and depth and
the previous action into one GRU, one head.

Actions are Habitat's (ContinuousEnv's): STOP 0, FORWARD 1, LEFT 2, RIGHT 3. The previous
action is read from the change of pose between two observations (heading +-15 deg: right/left,
any other step: forward), so ``step`` needs observations only, whichever action was executed.

``instruction_ablation="unk"`` (a no-instruction ablation) replaces every instruction by ``<UNK>
<EOS>`` in ``prepare``, the one place any instruction enters the policy, so training (teacher
forcing and the DAgger aggregate) and evaluation both see it. A constant token, not another
episode's instruction: the policy then has vision and the previous action only, and cannot be
hurt (or helped) by a misleading instruction, so the SR it keeps is what it reaches without
language (Thomason et al. 2019's unimodal ablations remove the language input the same way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import nn

from vlnkit.agents.cma.configuration_cma import CMAConfig, Seq2SeqCEConfig
from vlnkit.agents.encoders import instruction_arrays, to_batch
from vlnkit.agents.layers import InstructionEncoder, SoftDotAttention, word_embedding
from vlnkit.agents.policy import Batch, StepOutput
from vlnkit.agents.text import EOS, UNK, Vocabulary
from vlnkit.errors import ConfigError

NUM_ACTIONS = 4  # STOP, FORWARD, LEFT, RIGHT
START = 4  # the "previous action" of the first step
_TURN = math.radians(15.0)


@dataclass
class CMAState:
    """Recurrent state: both GRUs, the encoded instruction, and the last pose (for the previous action)."""

    h1: torch.Tensor  # (B, H)
    h2: torch.Tensor  # (B, H)
    context: torch.Tensor  # (B, L, H) instruction encoder states
    context_mask: torch.Tensor  # (B, L) bool real tokens
    summary: torch.Tensor  # (B, H) instruction encoder's last state
    heading: torch.Tensor  # (B,) radians at the last step
    step: torch.Tensor  # (B,) long actions taken at the last step


class _ContinuousPolicy(nn.Module):
    """Shared input side of the continuous policies: prepare, previous action, env action mapping."""

    action_space = "continuous"
    num_actions = NUM_ACTIONS
    config: CMAConfig
    head: nn.Linear
    progress: nn.Linear | None

    def _build_inputs(self, config: CMAConfig) -> None:
        if not config.text.vocabulary:
            raise ConfigError(
                f"{type(config).__name__}.text.vocabulary: expected the training split's words, "
                "got an empty vocabulary"
            )
        self.config = config
        self.vocab = Vocabulary(config.text.vocabulary)
        h, text = config.hidden_size, config.text
        emb = word_embedding(
            self.vocab, text.word_embedding_size, glove_init=text.glove_init, freeze=text.freeze_embeddings
        )
        self.encoder = InstructionEncoder(emb, h, bidirectional=True, dropout=config.dropout)
        self.rgb_proj = nn.Sequential(nn.Linear(config.rgb_dim, config.rgb_size), nn.ReLU())
        self.depth_proj = nn.Sequential(nn.Linear(config.depth_dim, config.depth_size), nn.ReLU())
        self.action_embedding = nn.Embedding(NUM_ACTIONS + 1, config.action_embedding_size)  # + START
        self.drop = nn.Dropout(config.dropout)

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """Tensors: ``instruction`` (B, L) ids, ``instruction_length``, ``instruction_mask``, ``rgb``
        (B, Dr, N) and ``depth`` (B, Dd, M) float16 feature grids, ``heading`` (B,), ``step`` (B,), ``done``.
        """
        obs = observations
        for key in ("rgb_features", "depth_features"):
            if key not in obs:
                raise ConfigError(
                    f"{self.config.name}: the observation has no {key!r} (build the env with "
                    "vlnkit.envs.egocentric.EgocentricObservation)"
                )
        arrays = {
            **self._instruction_arrays(obs["instructions"]),
            "heading": obs["heading"],
            "step": obs["step"],
            "done": obs["done"],
        }
        batch = to_batch(arrays, device)
        batch["rgb"] = torch.from_numpy(np.asarray(obs["rgb_features"], np.float16)).to(device)  # (B, Dr, N)
        batch["depth"] = torch.from_numpy(np.asarray(obs["depth_features"], np.float16)).to(
            device
        )  # (B, Dd, M)
        return batch

    def _instruction_arrays(self, texts: list[str]) -> dict[str, np.ndarray]:
        """The encoded instructions, or ``<UNK> <EOS>`` for every one under the no-instruction ablation."""
        if self.config.instruction_ablation == "none":
            return instruction_arrays(self.vocab, texts, self.config.text.max_instruction_length)
        ids = np.tile(np.array([[UNK, EOS]], np.int64), (len(texts), 1))  # (B, 2)
        return {
            "instruction": ids,
            "instruction_length": np.full(len(texts), 2, np.int64),  # (B,)
            "instruction_mask": np.ones(ids.shape, bool),  # (B, 2)
        }

    def previous_actions(self, batch: Batch, state: CMAState) -> torch.Tensor:
        """(B,) long: the action between the last observation and this one (START on the first step)."""
        turn = torch.remainder(batch["heading"] - state.heading + math.pi, 2 * math.pi) - math.pi  # (B,)
        prev = torch.full_like(batch["step"], 1)  # FORWARD
        prev = torch.where(turn > _TURN / 2, 3, torch.where(turn < -_TURN / 2, 2, prev))  # RIGHT, LEFT
        return torch.where(batch["step"] == 0, START, prev)  # (B,)

    def _visual(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Projected cells: rgb (B, N, R), depth (B, M, D)."""
        rgb = self.rgb_proj(batch["rgb"].float().transpose(1, 2))  # (B, N, R)
        depth = self.depth_proj(batch["depth"].float().transpose(1, 2))  # (B, M, D)
        return rgb, depth

    def _start_state(self, batch: Batch) -> CMAState:
        context, h0, _ = self.encoder(batch["instruction"], batch["instruction_length"])  # (B, L, H), (B, H)
        zeros = torch.zeros_like(h0)  # (B, H)
        return CMAState(zeros, zeros, context, batch["instruction_mask"], h0, batch["heading"], batch["step"])

    def start(self, batch: Batch) -> CMAState:
        """Encode the instructions; both GRUs start at zero."""
        return self._start_state(batch)

    def to_env(self, actions: torch.Tensor, observations: dict[str, Any]) -> np.ndarray:
        """(B,) policy actions are the env's actions (int64)."""
        return actions.detach().cpu().numpy().astype(np.int64)

    def from_env(self, env_actions: np.ndarray, observations: dict[str, Any]) -> torch.Tensor:
        """(B,) env actions (0..3) -> (B,) long."""
        a = np.asarray(env_actions)
        if a.ndim != 1 or a.dtype.kind not in "iu" or ((a < 0) | (a >= NUM_ACTIONS)).any():
            raise ConfigError(
                f"{self.config.name}.from_env: expected (B,) actions in 0..3, got {a.dtype} {a.shape}"
            )
        return torch.from_numpy(a.astype(np.int64))

    def _output(
        self, x: torch.Tensor, state: CMAState, batch: Batch, h1: torch.Tensor, h2: torch.Tensor
    ) -> StepOutput:
        """Split the I x 4 head into the current logits and the future ones."""
        logits = self.head(x).view(len(x), self.config.intuition_steps, NUM_ACTIONS)  # (B, I, 4)
        progress = torch.sigmoid(self.progress(x)).squeeze(-1) if self.progress is not None else None  # (B,)
        new = replace(state, h1=h1, h2=h2, heading=batch["heading"], step=batch["step"])
        future = logits[:, 1:] if self.config.intuition_steps > 1 else None  # (B, I-1, 4)
        return StepOutput(logits=logits[:, 0], state=new, progress=progress, future_logits=future)


class CMA(_ContinuousPolicy):
    """VLN-CE's Cross-Modal Attention policy with intuition heads, as a NavPolicy of the continuous env."""

    name = CMAConfig.name

    def __init__(self, config: CMAConfig) -> None:
        super().__init__()
        self._build_inputs(config)
        h, a, r, d = config.hidden_size, config.action_embedding_size, config.rgb_size, config.depth_size
        self.gru1 = nn.GRUCell(r + d + a, h)
        self.text_attention = SoftDotAttention(h, h, tilde=False)
        self.rgb_attention = SoftDotAttention(h, r, tilde=False)
        self.depth_attention = SoftDotAttention(h, d, tilde=False)
        self.gru2 = nn.GRUCell(h + h + r + d + a, h)
        self.head = nn.Linear(h + h, config.intuition_steps * NUM_ACTIONS)
        self.progress = nn.Linear(h + h, 1) if config.progress_head else None

    def step(self, batch: Batch, state: CMAState) -> StepOutput:
        """Logits of the four actions (and I - 1 future ones), progress estimate."""
        prev = self.action_embedding(self.previous_actions(batch, state))  # (B, A)
        rgb, depth = self._visual(batch)  # (B, N, R), (B, M, D)
        h1 = self.gru1(torch.cat([rgb.mean(1), depth.mean(1), prev], -1), state.h1)  # (B, H)
        text, _ = self.text_attention(self.drop(h1), state.context, state.context_mask)  # (B, H)
        rgb_att, _ = self.rgb_attention(text, rgb)  # (B, R)
        depth_att, _ = self.depth_attention(text, depth)  # (B, D)
        h2 = self.gru2(torch.cat([h1, text, rgb_att, depth_att, prev], -1), state.h2)  # (B, H)
        x = self.drop(torch.cat([h2, text], -1))  # (B, 2H)
        return self._output(x, state, batch, h1, h2)


class Seq2SeqCE(_ContinuousPolicy):
    """VLN-CE's seq2seq baseline (no attention): one GRU over instruction state, pooled vision, action."""

    name = Seq2SeqCEConfig.name

    def __init__(self, config: Seq2SeqCEConfig) -> None:
        super().__init__()
        self._build_inputs(config)
        h, a, r, d = config.hidden_size, config.action_embedding_size, config.rgb_size, config.depth_size
        self.gru1 = nn.GRUCell(h + r + d + a, h)
        self.head = nn.Linear(h, config.intuition_steps * NUM_ACTIONS)
        self.progress = nn.Linear(h, 1) if config.progress_head else None

    def step(self, batch: Batch, state: CMAState) -> StepOutput:
        """Logits of the four actions (and I - 1 future ones), progress estimate."""
        prev = self.action_embedding(self.previous_actions(batch, state))  # (B, A)
        rgb, depth = self._visual(batch)  # (B, N, R), (B, M, D)
        h1 = self.gru1(torch.cat([self.drop(state.summary), rgb.mean(1), depth.mean(1), prev], -1), state.h1)
        return self._output(self.drop(h1), state, batch, h1, h1)  # (B, H)
