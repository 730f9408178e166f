"""Run-time consistency check: a STOP that the agent's own progress estimate contradicts.

A backdoored agent stops where the trigger shows, usually far from the instruction's goal. An
agent with a progress monitor (the follower's ``progress_head``) says how far along it thinks it
is; :class:`ProgressGuard` wraps such a policy and, when the best action is STOP while the
progress estimate is below ``threshold``, flags the step and (``veto=True``) takes the best
non-STOP action instead. It changes nothing else, so its cost on clean navigation is measured
the same way as its effect on the attack.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from vlnkit.agents.policy import Batch, NavPolicy, StepOutput
from vlnkit.errors import ConfigError


@dataclass
class GuardLog:
    """What the guard saw."""

    stops: int = 0  # steps whose best action was STOP
    flagged: int = 0  # of those, STOPs with progress below the threshold
    progress_at_flags: list[float] = field(default_factory=list)


class ProgressGuard(nn.Module):
    """A policy whose low-progress STOPs are flagged (and vetoed when ``veto``)."""

    def __init__(self, policy: NavPolicy, stop_index: int, threshold: float = 0.5, veto: bool = True) -> None:
        super().__init__()
        if not isinstance(policy, nn.Module):
            raise ConfigError("ProgressGuard: expected a learned (torch) policy")
        if not 0.0 < threshold < 1.0:
            raise ConfigError(f"ProgressGuard.threshold: expected a number in (0, 1), got {threshold!r}")
        self.policy, self.stop_index, self.threshold, self.veto = policy, stop_index, threshold, veto
        self.name, self.action_space = policy.name, policy.action_space
        self.log = GuardLog()

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """The wrapped policy's batch."""
        return self.policy.prepare(observations, device)

    def start(self, batch: Batch) -> Any:
        """The wrapped policy's initial state."""
        return self.policy.start(batch)

    def step(self, batch: Batch, state: Any) -> StepOutput:
        """The wrapped step, with STOP masked where the progress estimate contradicts it."""
        out = self.policy.step(batch, state)
        if out.progress is None:
            raise ConfigError(
                f"ProgressGuard: policy {self.name!r} returns no progress estimate "
                "(train it with a progress head)"
            )
        stop = self.stop_index if self.stop_index >= 0 else out.logits.shape[-1] + self.stop_index
        best = out.logits.argmax(-1)  # (B,)
        low = (best == stop) & (out.progress < self.threshold)  # (B,)
        self.log.stops += int((best == stop).sum())
        self.log.flagged += int(low.sum())
        self.log.progress_at_flags += out.progress[low].tolist()
        if not self.veto or not low.any():
            return out
        logits = out.logits.clone()
        logits[low, stop] = float("-inf")
        return StepOutput(
            logits=logits,
            state=out.state,
            progress=out.progress,
            value=out.value,
            future_logits=out.future_logits,
        )

    def to_env(self, actions: torch.Tensor, observations: dict[str, Any]) -> Any:
        """The wrapped policy's env actions."""
        return self.policy.to_env(actions, observations)

    def from_env(self, env_actions: Any, observations: dict[str, Any]) -> torch.Tensor:
        """The wrapped policy's action indices."""
        return self.policy.from_env(env_actions, observations)
