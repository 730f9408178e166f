"""Self-tuning (VIM-Net section 4.3's correction, the issue's item 5): step back when matching stays low.

Bookkeeping per agent, kept beside the recurrent state during greedy evaluation (never in
training, where the feedback rule picks the actions): a stack of the places left by forward
moves (viewpoint + the matching state there), how many low-scoring moves came in a row, and the
edges already tried and abandoned. When ``patience`` low moves came in a row and the agent may
still step back, its action is forced to the candidate leading to the viewpoint it came from;
that move is an edge of the nav-graph like any other (the env offers only neighbours), so the
trajectory stays valid for the official scorer and its length counts in TL and SPL. Back there,
the abandoned candidate is masked and the agent chooses again. A previous viewpoint that is not
among the current candidates (a one-way edge) cannot be stepped back to: the agent goes on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

Snapshot = dict[str, Any]  # one agent's matching state at a place: viewpoint and tensors


@dataclass
class SelfTuning:
    """Per-agent self-tuning bookkeeping of a batch of B agents (see the module docstring)."""

    batch: int
    stack: list[list[Snapshot]] = field(default_factory=list)  # places left by forward moves
    banned: list[set[tuple[int, int]]] = field(default_factory=list)  # (from, to) edges abandoned
    here: list[Snapshot | None] = field(default_factory=list)  # the snapshot at the current place
    returning: list[Snapshot | None] = field(default_factory=list)  # the place being stepped back to
    low: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (B,) low moves in a row
    used: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (B,) step-backs made
    events: list[list[tuple[int, int, int]]] = field(default_factory=list)  # (step, from, to) per agent

    def __post_init__(self) -> None:
        b = self.batch
        self.stack = [[] for _ in range(b)]
        self.banned = [set() for _ in range(b)]
        self.here = [None] * b
        self.returning = [None] * b
        self.low = np.zeros(b, dtype=np.int64)
        self.used = np.zeros(b, dtype=np.int64)
        self.events = [[] for _ in range(b)]

    def arrived_back(self, b: int, viewpoint: int) -> Snapshot | None:
        """The snapshot to restore when agent ``b`` has just stepped back to ``viewpoint``."""
        snap = self.returning[b]
        self.returning[b] = None
        return snap if snap is not None and snap["viewpoint"] == viewpoint else None

    def moved_forward(self, b: int, score: float, threshold: float) -> None:
        """Record a forward move of agent ``b`` that scored ``score``: push the place it left."""
        if self.here[b] is not None:
            self.stack[b].append(self.here[b])  # type: ignore[arg-type]
        self.low[b] = self.low[b] + 1 if score < threshold else 0

    def back_target(self, b: int, candidates: np.ndarray, patience: int, limit: int) -> int | None:
        """The candidate slot agent ``b`` must take to step back now, or None."""
        if self.low[b] < patience or self.used[b] >= limit or not self.stack[b]:
            return None
        hits = np.flatnonzero(candidates == self.stack[b][-1]["viewpoint"])
        return int(hits[0]) if len(hits) else None

    def step_back(self, b: int, step: int, current: int) -> None:
        """Agent ``b`` steps back from ``current``: ban the edge it came by, restore the place on arrival."""
        snap = self.stack[b].pop()
        self.banned[b].add((int(snap["viewpoint"]), current))
        self.returning[b] = snap
        self.used[b] += 1
        self.low[b] = 0
        self.events[b].append((step, current, int(snap["viewpoint"])))

    def banned_mask(self, viewpoint: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """(B, K) bool: candidates abandoned from each agent's current viewpoint."""
        out = np.zeros(candidates.shape, dtype=bool)
        for b, edges in enumerate(self.banned):
            for k, vp in enumerate(candidates[b].tolist()):
                out[b, k] = vp >= 0 and (int(viewpoint[b]), vp) in edges
        return out


def force_action(logits: torch.Tensor, rows: list[int], slots: list[int]) -> torch.Tensor:
    """``logits`` (B, A) with each row in ``rows`` allowing only its slot (the step back)."""
    if not rows:
        return logits
    out = logits.clone()
    out[rows] = float("-inf")
    out[rows, slots] = 0.0
    return out
