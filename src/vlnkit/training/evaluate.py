"""Greedy evaluation of a learned policy: the agents' rollout loop -> official-format submission -> scores."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from vlnkit.agents.policy import GreedyPolicyAgent, NavPolicy
from vlnkit.agents.rollout import rollout
from vlnkit.agents.step_records import RecordingPolicyAgent
from vlnkit.datasets.episode import Episode
from vlnkit.envs import NavEnv
from vlnkit.errors import ConfigError
from vlnkit.evaluation import score_submission
from vlnkit.evaluation.scorer import GraphSource
from vlnkit.training.rollouts import module_of


def greedy_trajectories(
    policy: NavPolicy, env: NavEnv, episodes: Sequence[Episode], device: torch.device, *,
    progress: bool = False, record_steps: bool = False,
) -> list[dict[str, Any]]:
    """Submission records of the policy's argmax actions on every episode (the agents' rollout loop).

    With ``record_steps`` each record also carries ``steps``: the policy's action probabilities at
    every decision (:mod:`vlnkit.agents.step_records`), which ``vlnkit view`` shows per step.
    """
    module = module_of(policy)
    was_training = module.training
    module.eval()
    try:
        if not record_steps:
            return rollout(env, GreedyPolicyAgent(policy, device), episodes, progress=progress, desc="eval")
        agent = RecordingPolicyAgent(policy, device, _viewpoint_ids(env))
        return agent.attach_steps(rollout(env, agent, episodes, progress=progress, desc="eval"))
    finally:
        module.train(was_training)


def _viewpoint_ids(env: NavEnv) -> Sequence[str]:
    tables = getattr(env, "tables", None)
    if tables is None:
        raise ConfigError(f"step records need a nav-graph env (viewpoint ids); {type(env).__name__} has none")
    return list(tables.viewpoint_ids)


def submission_of(records: Sequence[dict[str, Any]]) -> dict[str, list[Any]]:
    """Submission records as the scorer's ``instr_id -> trajectory`` mapping."""
    return {r["instr_id"]: r["trajectory"] for r in records}


def evaluate_policy(
    policy: NavPolicy, env: NavEnv, episodes: Sequence[Episode], graphs: GraphSource,
    device: torch.device,
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Greedy rollout on ``episodes`` scored with the official metrics: (summary, submission records)."""
    records = greedy_trajectories(policy, env, episodes, device)
    _, summary = score_submission(submission_of(records), episodes, graphs, source="evaluation")
    return summary, records
