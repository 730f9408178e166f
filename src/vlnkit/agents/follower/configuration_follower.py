"""Configuration of the EnvDrop-style follower (Tan et al. 2019)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig
from vlnkit.agents.text import TextConfig
from vlnkit.config import ConfigBase, option


@dataclass(frozen=True)
class FollowerConfig(ConfigBase):
    """Bi-LSTM instruction encoder, attentive LSTM decoder, candidate scoring (panoramic actions)."""

    name: ClassVar[str] = "follower"
    text: TextConfig = option(factory=TextConfig, help="vocabulary and word embeddings")
    features: FeatureConfig = option(factory=FeatureConfig, help="what describes views and candidates")
    hidden_size: int = option(
        256, help="encoder (both directions together) and decoder size; even (EnvDrop: 512)")
    action_embedding_size: int = option(
        64, help="size of the previous action's embedded feature (EnvDrop: 64)")
    dropout: float = option(0.5, help="dropout on embeddings and decoder states (EnvDrop: 0.5)")
    feature_dropout: float = option(
        0.3, help="environmental dropout of image/object channels, one mask per episode")
    progress_head: bool = option(
        False, help="predict progress toward the goal, sigmoid (B,) (progress monitor)")
    value_head: bool = option(False, help="a critic (B,) for A2C")
    future_steps: int = option(0, help="k > 0: also score the next k actions, (B, k, K + 1) (INTUIT-style)")
    objects: ObjectModuleConfig = option(
        factory=ObjectModuleConfig, help="per-object OLC module and its ablation switches (Ossandon 2023)")

    def validate(self) -> None:
        self.check_positive("hidden_size", "action_embedding_size")
        if self.hidden_size % 2:
            self.fail("hidden_size", "an even integer (split between the two LSTM directions)",
                      self.hidden_size)
        self.check_fraction("dropout", "feature_dropout")
        if self.future_steps < 0:
            self.fail("future_steps", "an integer >= 0", self.future_steps)
