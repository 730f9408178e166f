"""The contract between learned navigation policies and the training loops.

A policy turns the env's numpy observations into tensors (``prepare``), encodes the
instructions once per episode (``start``), then scores actions step by step (``step``).
Action indices are the policy's own (``num_actions``); ``to_env``/``from_env`` translate
to and from the env's action format, so a loop never needs to know the action space.

Panoramic policies score ``K + 1`` actions: the K candidate slots of the observation and,
last, STOP. Low-level policies (Seq2Seq) score MatterSim's six: left, right, up, down,
forward, STOP.

:class:`GreedyPolicyAgent` wraps any such policy into the :class:`~vlnkit.agents.base.Agent`
contract, so learned policies and baselines are evaluated by the same loop
(:func:`vlnkit.agents.rollout.rollout`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

Batch = dict[str, torch.Tensor]  # one step's observations as tensors, described where built


@dataclass
class StepOutput:
    """What a policy returns for one step of a batch of B agents."""

    logits: torch.Tensor  # (B, A) action scores, invalid actions at -inf
    state: Any  # the recurrent state to pass to the next ``step``
    progress: torch.Tensor | None = None  # (B,) progress-monitor estimate in [0, 1], if the policy has one
    value: torch.Tensor | None = None  # (B,) critic's value estimate for A2C, if the policy has one
    future_logits: torch.Tensor | None = None  # (B, k, A) scores of the next k actions, if predicted
    aux_loss: torch.Tensor | None = None  # (B,) the policy's own weighted auxiliary losses (e.g. objects)


class NavPolicy(Protocol):
    """Any learned navigation policy (an ``nn.Module``) usable by the training loops."""

    name: str  # registry name, e.g. "seq2seq", "follower"
    action_space: str  # "panoramic" or "lowlevel": the env class it acts in

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """The env's numpy observation dict as tensors on ``device``."""
        ...

    def start(self, batch: Batch) -> Any:
        """Encode the instructions of a fresh batch; the initial recurrent state."""
        ...

    def step(self, batch: Batch, state: Any) -> StepOutput:
        """Score the actions of one step."""
        ...

    def to_env(self, actions: torch.Tensor, observations: dict[str, Any]) -> np.ndarray:
        """Policy action indices (B,) -> the env's actions."""
        ...

    def from_env(self, env_actions: np.ndarray, observations: dict[str, Any]) -> torch.Tensor:
        """The env's actions (e.g. a teacher's) -> policy action indices (B,) long."""
        ...


class GreedyPolicyAgent:
    """A learned policy as an :class:`~vlnkit.agents.base.Agent`: its best-scored action each step.

    Runs without gradients; put the module in eval mode first (``greedy_trajectories`` does).
    """

    def __init__(self, policy: NavPolicy, device: torch.device) -> None:
        self.policy = policy
        self.device = device
        self._batch: Batch | None = None  # the first observation's batch, prepared by ``begin``
        self._state: Any = None

    def begin(self, observations: dict[str, Any]) -> None:
        """Encode the new batch's instructions (the policy's ``start``)."""
        with torch.no_grad():
            self._batch = self.policy.prepare(observations, self.device)
            self._state = self.policy.start(self._batch)

    def act(self, observations: dict[str, Any]) -> np.ndarray:
        """The env actions of the policy's argmax for each agent."""
        return self.policy.to_env(self.scores(observations).logits.argmax(-1), observations)

    def scores(self, observations: dict[str, Any]) -> StepOutput:
        """The policy's step on this observation (no gradients); advances the recurrent state."""
        with torch.no_grad():
            batch = self._batch if self._batch is not None else self.policy.prepare(observations, self.device)
            self._batch = None
            out = self.policy.step(batch, self._state)
            self._state = out.state
            return out
