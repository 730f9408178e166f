"""The agent contract: ``begin`` when a batch of episodes starts, then ``act`` every step."""

from __future__ import annotations

from typing import Any, Protocol

Observations = dict[str, Any]


class Agent(Protocol):
    """A policy over batched observations."""

    def begin(self, observations: Observations) -> None:
        """Called with the first observation of a new batch of episodes."""
        ...

    def act(self, observations: Observations) -> Any:
        """One action per agent of the batch, in the env's action format."""
        ...
