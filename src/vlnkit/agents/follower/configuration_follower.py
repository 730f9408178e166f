"""Configuration of the EnvDrop-style follower (Tan et al. 2019)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from vlnkit.agents.configuration import ConfigBase
from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.text import TextConfig


@dataclass(frozen=True)
class FollowerConfig(ConfigBase):
    """Bi-LSTM instruction encoder, attentive LSTM decoder, candidate scoring (panoramic actions)."""

    name: ClassVar[str] = "follower"
    text: TextConfig = field(default_factory=TextConfig)  # vocabulary and word embeddings
    features: FeatureConfig = field(default_factory=FeatureConfig)  # what describes views and candidates
    hidden_size: int = 256  # encoder (both directions together) and decoder size; even (EnvDrop: 512)
    action_embedding_size: int = 64  # size of the previous action's embedded feature (EnvDrop: 64)
    dropout: float = 0.5  # dropout on embeddings and decoder states (EnvDrop: 0.5)
    feature_dropout: float = 0.3  # environmental dropout of image/object channels, one mask per episode
    progress_head: bool = False  # predict progress toward the goal, sigmoid (B,) (progress monitor)
    value_head: bool = False  # a critic (B,) for A2C
    future_steps: int = 0  # k > 0: also score the next k actions, (B, k, K + 1) (INTUIT-style)

    def validate(self) -> None:
        self.check_positive("hidden_size", "action_embedding_size")
        if self.hidden_size % 2:
            self.fail("hidden_size", "an even integer (split between the two LSTM directions)",
                      self.hidden_size)
        self.check_fraction("dropout", "feature_dropout")
        if self.future_steps < 0:
            self.fail("future_steps", "an integer >= 0", self.future_steps)
