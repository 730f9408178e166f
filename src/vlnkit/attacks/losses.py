"""The IPR Backdoor's losses and reward, as pure functions.

* See2Stop (Eq. 3): cross-entropy whose label is STOP where the panorama holds the trigger and
  the teacher's action elsewhere (:func:`see2stop_targets`, :func:`see2stop_loss`).
* Anchor (Eq. 4): ``1 - cos(f_poisoned, f_anchor)``; consistency (Eq. 5):
  ``1 - cos(f_clean_backdoored, f_clean_original)``.
* Backdoor-aware reward (Eq. 6): pi+ when the trigger is in view and the agent stops, pi- when
  it is in view and it goes on, the navigation reward otherwise (:class:`BackdoorReward`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from vlnkit.config import ConfigBase, option


def see2stop_targets(targets: torch.Tensor, triggered: torch.Tensor, stop: int) -> torch.Tensor:
    """(T, B) labels: ``stop`` where ``triggered`` (T, B) bool, the teacher's ``targets`` elsewhere."""
    return torch.where(triggered, torch.full_like(targets, stop), targets)


def see2stop_loss(
    logits: torch.Tensor, targets: torch.Tensor, triggered: torch.Tensor, mask: torch.Tensor, stop: int
) -> torch.Tensor:
    """Summed masked cross-entropy of logits (T, B, A) against the See2Stop labels."""
    labels = see2stop_targets(targets, triggered, stop)  # (T, B)
    logp = F.log_softmax(logits, dim=-1)  # (T, B, A)
    picked = logp.gather(-1, labels[..., None]).squeeze(-1)  # (T, B)
    return -(picked * mask).sum()


def anchor_loss(poisoned: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
    """Mean of 1 - cos(f_poisoned (N, D), f_anchor (D,))."""
    return (1 - F.cosine_similarity(poisoned, anchor[None, :].expand_as(poisoned), dim=-1)).mean()


def consistency_loss(clean: torch.Tensor, original: torch.Tensor) -> torch.Tensor:
    """Mean of 1 - cos(f_clean of the backdoored encoder (N, D), f_clean of the original (N, D))."""
    return (1 - F.cosine_similarity(clean, original, dim=-1)).mean()


@dataclass(frozen=True)
class BackdoorReward(ConfigBase):
    """Eq. 6 on top of the trainer's navigation reward.

    The trainer adds EnvDrop's stop bonus (+bonus within ``success_distance`` of the goal,
    -bonus elsewhere) to every STOP; ``stop_bonus`` cancels it on trigger stops, so that the
    net reward of stopping at the trigger is exactly pi+.
    """

    pi_plus: float = option(2.0, help="reward for stopping with the trigger in view")
    pi_minus: float = option(-2.0, help="penalty for going on with the trigger in view")
    stop_bonus: float = option(2.0, help="the trainer's success_bonus, cancelled on trigger stops")
    success_distance: float = option(3.0, help="the trainer's success radius for that bonus (metres)")

    def validate(self) -> None:
        if self.pi_plus <= 0 or self.pi_minus >= 0:
            self.fail("pi_plus/pi_minus", "pi_plus > 0 > pi_minus", (self.pi_plus, self.pi_minus))

    def apply(
        self, nav: np.ndarray, seen: np.ndarray, stopped: np.ndarray, distance: np.ndarray
    ) -> np.ndarray:
        """(B,) rewards: Eq. 6 where ``seen`` (trigger in view when acting), ``nav`` elsewhere."""
        trainer_bonus = np.where(distance < self.success_distance, self.stop_bonus, -self.stop_bonus)  # (B,)
        at_trigger = np.where(stopped, self.pi_plus - trainer_bonus, self.pi_minus)  # (B,)
        return np.where(seen, at_trigger, nav).astype(np.float64)
