"""The order in which training episodes are drawn: a seeded permutation per epoch, resumable."""

from __future__ import annotations

from typing import Any

import numpy as np

from vlnkit.errors import ConfigError


class EpisodeOrder:
    """Draws global batches of episode indices, epoch after epoch; the state is (epoch, cursor).

    Epoch e's order is ``default_rng([seed, e]).permutation(n)``, so it needs no stored
    permutation, and every data-parallel rank draws the same global batch.
    """

    def __init__(self, size: int, seed: int, *, shuffle: bool = True) -> None:
        if size < 1:
            raise ConfigError("EpisodeOrder: expected at least one training episode, got 0")
        self.size, self.seed, self.shuffle = size, seed, shuffle
        self.epoch, self.cursor = 0, 0
        self._perm = self._permutation(0)

    def _permutation(self, epoch: int) -> np.ndarray:
        if not self.shuffle:
            return np.arange(self.size)
        return np.random.default_rng([self.seed, epoch]).permutation(self.size)

    def take(self, n: int) -> list[int]:
        """The next n indices, continuing into the next epoch's order when this one runs out."""
        out: list[int] = []
        while len(out) < n:
            step = min(n - len(out), self.size - self.cursor)
            out.extend(self._perm[self.cursor : self.cursor + step].tolist())
            self.cursor += step
            if self.cursor == self.size:
                self.epoch, self.cursor = self.epoch + 1, 0
                self._perm = self._permutation(self.epoch)
        return out

    def state_dict(self) -> dict[str, Any]:
        """The resumable state."""
        return {"epoch": self.epoch, "cursor": self.cursor, "size": self.size}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a saved state (of an order over as many episodes)."""
        if state.get("size") != self.size:
            raise ConfigError(f"EpisodeOrder: the checkpoint was drawn over {state.get('size')} episodes, "
                              f"this run has {self.size}")
        self.epoch, self.cursor = int(state["epoch"]), int(state["cursor"])
        self._perm = self._permutation(self.epoch)
