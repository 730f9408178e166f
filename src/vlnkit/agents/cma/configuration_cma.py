"""Configurations of VLN-CE's Cross-Modal Attention agent and its seq2seq baseline (Krantz et al. 2020)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vlnkit.agents.text import TextConfig
from vlnkit.config import ConfigBase, option
from vlnkit.envs.depth_encoder import DEPTH_CHANNELS
from vlnkit.envs.egocentric import RGB_DIM

INSTRUCTION_ABLATIONS = ("none", "unk")


@dataclass(frozen=True)
class CMAConfig(ConfigBase):
    """Cross-Modal Attention (VLN-CE): instruction, RGB, depth attention, two GRUs, k-step intuition heads."""

    name: ClassVar[str] = "cma"
    text: TextConfig = option(factory=TextConfig, help="vocabulary and word embeddings")
    hidden_size: int = option(256, help="GRU and instruction-encoder size (VLN-CE: 512)")
    rgb_dim: int = option(RGB_DIM, help="channels of the RGB feature grid (EfficientNet-Lite0: 1280)")
    depth_dim: int = option(DEPTH_CHANNELS, help="channels of the depth feature grid (the depth CNN's)")
    rgb_size: int = option(256, help="RGB cell projection size (VLN-CE: 256)")
    depth_size: int = option(128, help="depth cell projection size (VLN-CE: 128)")
    action_embedding_size: int = option(32, help="previous-action embedding size (VLN-CE: 32)")
    intuition_steps: int = option(
        1, help="I, actions predicted per step: the current one and I - 1 future ones (INTUIT-VLNCE: 15)"
    )
    progress_head: bool = option(True, help="a progress-monitor head (Ma et al. 2019), as VLN-CE's CMA+PM")
    dropout: float = option(0.1, help="dropout on the instruction encoding and the GRU states")
    instruction_ablation: str = option(
        "none",
        help="'unk': every instruction is replaced, in training and evaluation, by the one token <UNK> "
        "(a no-instruction ablation; the vocabulary and weights are unchanged); 'none': the instruction",
    )

    def validate(self) -> None:
        self.check_positive(
            "hidden_size", "rgb_dim", "depth_dim", "rgb_size", "depth_size", "action_embedding_size"
        )
        if not isinstance(self.intuition_steps, int) or self.intuition_steps < 1:
            self.fail("intuition_steps", "I >= 1 (1: no intuition heads)", self.intuition_steps)
        self.check_fraction("dropout")
        self.check_choice("instruction_ablation", INSTRUCTION_ABLATIONS)


@dataclass(frozen=True)
class Seq2SeqCEConfig(CMAConfig):
    """VLN-CE's seq2seq baseline: instruction LSTM state, pooled RGB and depth, one GRU, no attention."""

    name: ClassVar[str] = "seq2seq_ce"
