"""Configuration of the cross-modal transformer agent (RecBERT / HAMT-style)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig
from vlnkit.agents.text import TextConfig
from vlnkit.config import ConfigBase, option

TEXT_INITS = ("minilm", "scratch", "pretrained")
HISTORIES = ("hamt", "recurrent")
PANORAMAS = ("tokens", "keys")


@dataclass(frozen=True)
class TransformerConfig(ConfigBase):
    """BERT instruction encoder, panorama and history tokens, cross-modal layers, candidate scoring."""

    name: ClassVar[str] = "transformer"
    text: TextConfig = option(
        factory=TextConfig, help="instruction length; vocabulary and word vectors of text_init 'scratch'")
    features: FeatureConfig = option(factory=FeatureConfig, help="what describes views and candidates")
    text_init: str = option(
        "minilm", help="language encoder: 'minilm' = offline all-MiniLM-L6-v2 (6 layers, 384 wide, "
        "12 heads, its WordPiece tokenizer; needs vlnkit[transformer]), 'scratch' = a BERT of text_layers "
        "over the run's own vocabulary, 'pretrained' = the BERT folder or hub name in text_model")
    text_model: str = option(
        "", help="BERT folder (config.json, model.safetensors, vocab.txt) or hub name, for 'pretrained' "
        "(e.g. bert-base-uncased: 12 layers, 768 wide, as RecBERT/HAMT)")
    text_layers: int = option(4, help="layers of the 'scratch' language encoder (HAMT: 9)")
    freeze_text: bool = option(False, help="keep the language encoder fixed (it then runs without gradients)")
    hidden_size: int = option(256, help="width of the panorama, history and cross-modal layers (HAMT: 768)")
    heads: int = option(4, help="attention heads of every layer; divides hidden_size (HAMT: 12)")
    layers: int = option(4, help="cross-modal layers: observation and history attend to text (HAMT: 4)")
    intermediate_size: int = option(1024, help="feed-forward width of each layer (HAMT: 3072)")
    history: str = option(
        "hamt", help="'hamt' = one token per past step (chosen view + pooled panorama + step embedding), "
        "'recurrent' = one state token updated each step (RecBERT)")
    panorama: str = option(
        "tokens", help="'tokens' = the 36 views are tokens that every cross-modal layer updates (HAMT), "
        "'keys' = they are only attended to (keys of the self-attention), about 3x cheaper per step")
    max_history: int = option(32, help="step embeddings of the history; later steps share the last")
    dropout: float = option(0.1, help="dropout in every layer and on the inputs (BERT: 0.1)")
    progress_head: bool = option(
        False, help="predict progress toward the goal, sigmoid (B,) (progress monitor)")
    value_head: bool = option(False, help="a critic (B,) for A2C")
    objects: ObjectModuleConfig = option(
        factory=ObjectModuleConfig, help="object tokens in the cross-modal layers (Ossandon 2023's object "
        "transformer); the transformer reads enabled, max_objects, feature_dim and the aux weights "
        "(tokens are hidden_size wide; the OLC switches are the follower's)")

    def validate(self) -> None:
        self.check_positive("text_layers", "hidden_size", "heads", "layers", "intermediate_size",
                            "max_history")
        self.check_choice("text_init", TEXT_INITS)
        self.check_choice("history", HISTORIES)
        self.check_choice("panorama", PANORAMAS)
        self.check_fraction("dropout")
        if self.hidden_size % self.heads:
            self.fail("hidden_size", f"a multiple of heads ({self.heads})", self.hidden_size)
        if self.text_init == "pretrained" and not self.text_model:
            self.fail("text_model", "a BERT folder or hub name (text_init is 'pretrained')", self.text_model)
        if self.text_init != "pretrained" and self.text_model:
            self.fail("text_model", f"'' (text_init is {self.text_init!r}; use 'pretrained')",
                      self.text_model)
