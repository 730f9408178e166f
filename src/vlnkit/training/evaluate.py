"""Greedy evaluation of a learned policy: rollout -> official-format submission -> scores."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tqdm import tqdm

from vlnkit.agents.policy import NavPolicy
from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv
from vlnkit.evaluation import score_submission
from vlnkit.evaluation.scorer import GraphSource
from vlnkit.training.rollouts import module_of


def greedy_trajectories(
    policy: NavPolicy, env: BatchedNavEnv, episodes: Sequence[Episode], device: torch.device, *,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Submission records of the policy's argmax actions on every episode (batches padded with repeats)."""
    module = module_of(policy)
    was_training = module.training
    module.eval()
    b = env.batch_size
    records: list[dict[str, Any]] = []
    try:
        with torch.no_grad():
            for lo in tqdm(range(0, len(episodes), b), disable=not progress, desc="eval", unit="batch"):
                chunk = list(episodes[lo : lo + b])
                obs, _ = env.reset(options={"episodes": chunk + [chunk[0]] * (b - len(chunk))})
                batch = policy.prepare(obs, device)
                state = policy.start(batch)
                while True:
                    out = policy.step(batch, state)
                    obs, _, _, _, _ = env.step(policy.to_env(out.logits.argmax(-1), obs))
                    if obs["done"].all():
                        break
                    state, batch = out.state, policy.prepare(obs, device)
                records.extend(env.trajectories()[: len(chunk)])
    finally:
        module.train(was_training)
    return records


def submission_of(records: Sequence[dict[str, Any]]) -> dict[str, list[Any]]:
    """Submission records as the scorer's ``instr_id -> trajectory`` mapping."""
    return {r["instr_id"]: r["trajectory"] for r in records}


def evaluate_policy(
    policy: NavPolicy, env: BatchedNavEnv, episodes: Sequence[Episode], graphs: GraphSource,
    device: torch.device,
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Greedy rollout on ``episodes`` scored with the official metrics: (summary, submission records)."""
    records = greedy_trajectories(policy, env, episodes, device)
    _, summary = score_submission(submission_of(records), episodes, graphs, source="evaluation")
    return summary, records
