"""Per-step records of a learned policy's decisions, for ``vlnkit view``'s episode pages.

:class:`RecordingPolicyAgent` is :class:`~vlnkit.agents.policy.GreedyPolicyAgent` that also keeps,
for every agent and step, the probability it gave each action (labelled by the candidate's
viewpoint id, or the low-level action's name, and ``STOP``). :meth:`RecordingPolicyAgent.attach_steps`
then adds ``steps`` to the rollout's submission records: one entry per trajectory entry, the
decision taken on arriving at that entry's viewpoint, ``null`` where no decision was taken there
(a truncated episode's last entry, an entry the env added without a decision).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from vlnkit.agents.policy import GreedyPolicyAgent, NavPolicy

LOWLEVEL_LABELS = ("left", "right", "up", "down", "forward", "STOP")  # MatterSim's six, in policy order
SCORES_KEPT = 8  # the most probable actions kept per step (the viewer caps a record's scores)

Decision = tuple[int, dict[str, float]]  # (viewpoint index where it was taken, label -> probability)


class RecordingPolicyAgent(GreedyPolicyAgent):
    """A greedy policy agent that logs each agent's action probabilities at every step."""

    def __init__(self, policy: NavPolicy, device: torch.device, viewpoint_ids: Sequence[str]) -> None:
        super().__init__(policy, device)
        self.viewpoint_ids = viewpoint_ids  # global viewpoint index -> id (the env's tables)
        self.batches: list[list[list[Decision]]] = []  # per batch, per agent, the decisions in order

    def begin(self, observations: dict[str, Any]) -> None:
        super().begin(observations)
        self.batches.append([[] for _ in range(len(observations["done"]))])

    def act(self, observations: dict[str, Any]) -> np.ndarray:
        out = self.scores(observations)
        self._record(torch.softmax(out.logits.float(), dim=-1), observations)  # (B, A)
        return self.policy.to_env(out.logits.argmax(-1), observations)

    def _record(self, probs: torch.Tensor, observations: dict[str, Any]) -> None:
        labels = self._labels(probs.shape[1], observations)  # (A,) per agent: label of each action
        log = self.batches[-1]
        for b in np.flatnonzero(~np.asarray(observations["done"])).tolist():
            p = probs[b].tolist()
            best = sorted(range(len(p)), key=lambda a: -p[a])[:SCORES_KEPT]
            scores = {labels[b][a]: round(p[a], 4) for a in best if p[a] > 0 and labels[b][a]}
            log[b].append((int(observations["viewpoint"][b]), scores))

    def _labels(self, actions: int, observations: dict[str, Any]) -> list[list[str]]:
        """Per agent, the label of each policy action (empty for an invalid slot)."""
        size = len(observations["done"])
        if self.policy.action_space != "panoramic":
            return [list(LOWLEVEL_LABELS[:actions])] * size
        cands = np.asarray(observations["candidate_viewpoint"])  # (B, K) global indices, -1 padding
        out: list[list[str]] = [[] for _ in range(size)]
        for a in range(actions):
            env = self.policy.to_env(torch.full((size,), a, dtype=torch.long), observations)  # (B,)
            for b in range(size):
                k = int(env[b])
                vp = int(cands[b, k]) if 0 <= k < cands.shape[1] else -1
                out[b].append("STOP" if k < 0 else self.viewpoint_ids[vp] if vp >= 0 else "")
        return out

    def attach_steps(self, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """``records`` (the rollout's, in batch order) with each agent's ``steps`` added."""
        index = {vp: k for k, vp in enumerate(self.viewpoint_ids)}
        # Only the last batch is padded (rollout repeats its first episode), so the flat list of
        # agents lines up with the records and its tail of padding agents is dropped by the zip.
        agents = [agent for log in self.batches for agent in log]
        return [{**record, "steps": _align(record["trajectory"], decisions, index)}
                for record, decisions in zip(records, agents, strict=False)]


def _align(trajectory: list[list[Any]], decisions: list[Decision], index: dict[str, int]) -> list[Any]:
    """One entry per trajectory entry: the next decision, if it was taken at that entry's viewpoint.

    Decisions are matched in order and never across viewpoints, so an entry the env added without
    a decision (a truncated episode's end; a pose change that kept the viewpoint) gets null.
    """
    steps: list[Any] = [None] * len(trajectory)
    k = 0
    for t, entry in enumerate(trajectory):
        if k < len(decisions) and decisions[k][0] == index.get(str(entry[0]), -1):
            steps[t] = {"scores": decisions[k][1]}
            k += 1
    return steps
