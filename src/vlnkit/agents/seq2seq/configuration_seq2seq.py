"""Configuration of the Seq2Seq agent (Anderson et al. 2018)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from vlnkit.agents.configuration import ConfigBase
from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.text import TextConfig


@dataclass(frozen=True)
class Seq2SeqConfig(ConfigBase):
    """LSTM encoder-decoder with attention over the instruction, in the low-level action space."""

    name: ClassVar[str] = "seq2seq"
    text: TextConfig = field(default_factory=TextConfig)  # vocabulary and word embeddings
    features: FeatureConfig = field(default_factory=FeatureConfig)  # what describes the current view
    hidden_size: int = 256  # encoder and decoder LSTM size (Anderson et al.: 512)
    action_embedding_size: int = 32  # size of the previous action's embedding (decoder input)
    dropout: float = 0.5  # dropout on word embeddings, action embedding and the decoder state
    value_head: bool = False  # a critic (B,) for A2C (IL+RL)

    def validate(self) -> None:
        self.check_positive("hidden_size", "action_embedding_size")
        self.check_fraction("dropout")
