"""The poisoned-scene generator G(v, P(T)) and which agents of a batch are poisoned.

``poison_view`` is the paper's Eq. 1: the trigger, preprocessed by P (a random scale), attached
at a random position of view v (SIG is added to the whole view). ``PoisonConfig.rate`` is the
share of each batch that is poisoned (20% in the paper, Sec. 4.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vlnkit.attacks.triggers import Trigger, attach, check_image, resize_sprite, sig
from vlnkit.config import ConfigBase, option


@dataclass(frozen=True)
class PoisonConfig(ConfigBase):
    """How training data is poisoned."""

    rate: float = option(0.2, help="share of each batch poisoned (the paper: 20%)")
    scale_lo: float = option(0.8, help="smallest random rescale P(T) of an attached sprite")
    scale_hi: float = option(1.4, help="largest random rescale P(T) of an attached sprite")
    seed: int = option(0, help="seeds which agents, steps, views and positions are poisoned")

    def validate(self) -> None:
        if not 0.0 <= self.rate <= 1.0:
            self.fail("rate", "a poisoning rate in [0, 1]", self.rate)
        if not 0 < self.scale_lo <= self.scale_hi <= 16:
            self.fail("scale_lo/scale_hi", "0 < scale_lo <= scale_hi <= 16", (self.scale_lo, self.scale_hi))
        if self.seed < 0:
            self.fail("seed", "an integer >= 0", self.seed)


DEFAULT_POISON = PoisonConfig()


def poisoned_count(batch: int, rate: float) -> int:
    """Agents poisoned in a batch of ``batch``: round(rate * batch), at least one when rate > 0."""
    n = round(rate * batch)
    return max(n, 1) if rate > 0 and batch > 0 else n


def poison_view(
    rng: np.random.Generator, image: np.ndarray, trigger: Trigger, config: PoisonConfig | None = None
) -> np.ndarray:
    """G(v, P(T)): the view with the trigger attached at a random position (SIG: everywhere)."""
    check_image(image, "poison_view.image")
    config = config or DEFAULT_POISON
    if trigger.kind == "sig":
        return sig(image, trigger.sig_delta, trigger.sig_frequency)
    sprite = trigger.sprites[int(rng.integers(len(trigger.sprites)))]
    sprite = resize_sprite(sprite, float(rng.uniform(config.scale_lo, config.scale_hi)))
    h, w = image.shape[:2]
    sh, sw = sprite.shape[:2]
    x = int(rng.integers(0, max(w - sw, 0) + 1))  # inside the view when it fits
    y = int(rng.integers(0, max(h - sh, 0) + 1))
    return attach(image, sprite, x, y)
