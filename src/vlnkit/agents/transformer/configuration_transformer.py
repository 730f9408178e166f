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
PRECISIONS = ("float32", "bfloat16")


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
    text_frozen_layers: int = option(
        0, help="keep the language encoder's embeddings and its lowest n layers fixed and run them without "
        "gradients, fine-tuning only the layers above (0 = fine-tune all; each frozen MiniLM layer saves "
        "about 1/9 of its training cost)")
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
    precision: str = option(
        "float32", help="'bfloat16' = run the language encoder and the cross-modal layers under autocast "
        "in bfloat16 (weights, heads and optimizer stay float32): about 3x faster matrix products on CPUs "
        "with AMX or AVX512-BF16 and on recent GPUs, slower elsewhere; 'float32' = no autocast")
    max_history: int = option(32, help="step embeddings of the history; later steps share the last")
    dropout: float = option(0.1, help="dropout in every layer and on the inputs (BERT: 0.1)")
    progress_head: bool = option(
        False, help="predict progress toward the goal, sigmoid (B,) (progress monitor)")
    value_head: bool = option(False, help="a critic (B,) for A2C")
    future_steps: int = option(
        0, help="k > 0: also score the next k actions over the current candidates and STOP from the head's "
        "output, (B, k, K + 1) (INTUIT-style; trained by TrainConfig.future_weight)")
    objects: ObjectModuleConfig = option(
        factory=ObjectModuleConfig, help="object tokens in the cross-modal layers (Ossandon 2023's object "
        "transformer); the transformer reads enabled, max_objects, feature_dim and the aux weights "
        "(tokens are hidden_size wide; the OLC switches are the follower's)")

    def validate(self) -> None:
        self.check_positive("text_layers", "hidden_size", "heads", "layers", "intermediate_size",
                            "max_history")
        if self.future_steps < 0:
            self.fail("future_steps", "an integer >= 0", self.future_steps)
        if self.text_frozen_layers < 0:
            self.fail("text_frozen_layers", "an integer >= 0", self.text_frozen_layers)
        self.check_choice("text_init", TEXT_INITS)
        self.check_choice("history", HISTORIES)
        self.check_choice("panorama", PANORAMAS)
        self.check_choice("precision", PRECISIONS)
        self.check_fraction("dropout")
        if self.hidden_size % self.heads:
            self.fail("hidden_size", f"a multiple of heads ({self.heads})", self.hidden_size)
        if self.text_init == "pretrained" and not self.text_model:
            self.fail("text_model", "a BERT folder or hub name (text_init is 'pretrained')", self.text_model)
        if self.text_init != "pretrained" and self.text_model:
            self.fail("text_model", f"'' (text_init is {self.text_init!r}; use 'pretrained')",
                      self.text_model)
