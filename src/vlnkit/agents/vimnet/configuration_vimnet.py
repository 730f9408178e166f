"""Configuration of VIM-Net (vital information matching) on top of the EnvDrop-style follower."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vlnkit.agents.follower.configuration_follower import FollowerConfig
from vlnkit.agents.vimnet.signals import SIGNALS
from vlnkit.config import option

STAGES = ("joint", "matchers")


@dataclass(frozen=True)
class VimNetConfig(FollowerConfig):
    """The follower plus V-mat, T-mat, their combination with the action scores, and self-tuning.

    Every module is an ablation switch: with ``vmat``, ``tmat`` and ``self_tuning`` off the agent
    acts exactly as the follower it extends (the matchers' weights exist but score nothing).
    """

    name: ClassVar[str] = "vimnet"
    vmat: bool = option(
        True, help="V-mat: match the objects in each candidate's view against the next landmark")
    tmat: bool = option(True, help="T-mat: match the trajectory image since the last landmark against the "
                                   "sub-instruction's direction words")
    self_tuning: bool = option(
        False, help="evaluation only: step back to the previous viewpoint when the match score stays low "
                    "(off by default: it lowered SPL at every threshold tried, experiments/results/vimnet)")
    lam: float = option(0.75, help="val = lam * Psi + phi, the matchers' combined score (paper: 0.75)")
    stage: str = option(
        "joint", help="'matchers': the action scores are the matchers' alone (pretrain them with the "
                      "imitation loss); 'joint': follower scores + the learned weight times val (eq. 6)")
    raster_size: int = option(16, help="side in pixels of the trajectory memory image (a multiple of 4)")
    min_half_extent: float = option(2.0, help="metres from the image centre to its edge, at least")
    max_segment_steps: int = option(
        3, help="moves after which the next sub-instruction is aimed at even if no landmark was matched")
    advance_threshold: float = option(
        0.5, help="Psi (or phi without a landmark) above this: landmark reached")
    glove_threshold: float = option(
        0.75, help="cosine to a listed room/object word for an unlisted noun to count as a landmark; 1 = off")
    backtrack_signal: str = option(
        "margin", help="self-tuning: what scores a move (signals.py): 'val' its match score, 'margin' its "
                       "match score against the best other move's, 'prob' the agent's probability of it")
    backtrack_threshold: float = option(
        0.3, help="self-tuning: a move whose signal score (in [0, 1]) is below this counts as a low step")
    backtrack_patience: int = option(1, help="self-tuning: low steps in a row before stepping back")
    max_backtracks: int = option(2, help="self-tuning: step-backs allowed per episode")
    backtrack_at_stop: bool = option(
        False, help="self-tuning: also step back where the agent chooses STOP (off: a stop is respected)")

    def validate(self) -> None:
        super().validate()
        self.check_choice("stage", STAGES)
        self.check_choice("backtrack_signal", SIGNALS)
        self.check_positive("raster_size", "min_half_extent", "max_segment_steps", "backtrack_patience")
        if self.raster_size % 4:
            self.fail("raster_size", "a multiple of 4 (two 2x poolings)", self.raster_size)
        if self.lam < 0:
            self.fail("lam", "a number >= 0", self.lam)
        self.check_fraction("advance_threshold", "glove_threshold", "backtrack_threshold")
        if self.max_backtracks < 0:
            self.fail("max_backtracks", "an integer >= 0", self.max_backtracks)
        if self.stage == "matchers" and not (self.vmat or self.tmat):
            self.fail("stage", "'joint' when both vmat and tmat are off (no matcher to pretrain)", self.stage)
