"""Greedy evaluation of continuous policies: VLN-CE submissions, their scores, waypoint accuracy, collisions.

Scores are the continuous scorer's (:func:`vlnkit.evaluation.continuous_scorer.score_continuous_episode`,
the same numbers ``vlnkit score --world`` prints for the written submission) plus three rollout
metrics: ``wa`` (LAW's waypoint accuracy: the fraction of the episode's reference waypoints that
some position of the trajectory passes within ``WA_RADIUS`` = 0.5 m, Raychaudhuri et al. 2021),
``steps`` (actions taken) and ``collisions`` (forward steps stopped by geometry); and
``stopped`` (the agent called STOP) and ``sr_stop`` (success *and* STOP called: habitat's
Success rule, which VLN-CE reports; the scorer's ``sr`` also counts an agent cut off at the step
limit within the goal radius, e.g. one pushing into a wall near the goal).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from vlnkit.agents.base import Agent
from vlnkit.agents.policy import GreedyPolicyAgent, NavPolicy
from vlnkit.datasets.episode import Episode
from vlnkit.envs.continuous import ContinuousEnv, vlnce_entries
from vlnkit.errors import ConfigError
from vlnkit.evaluation.continuous_scorer import score_continuous_episode
from vlnkit.scenes.procedural.coords import habitat_to_matterport, storey_of

WA_RADIUS = 0.5  # metres (LAW-VLNCE's waypoint accuracy)


def waypoint_accuracy(positions: np.ndarray, waypoints: np.ndarray, radius: float = WA_RADIUS) -> float:
    """Fraction of (R, 3) waypoints within ``radius`` (in the floor plane) of some (T, 3) position."""
    if len(waypoints) == 0:
        return float("nan")
    gaps = np.linalg.norm(positions[None, :, [0, 2]] - waypoints[:, None, [0, 2]], axis=2)  # (R, T)
    return float((gaps.min(axis=1) <= radius).mean())


def greedy_continuous(
    policy: NavPolicy,
    env: ContinuousEnv,
    episodes: Sequence[Episode],
    device: torch.device,
    *,
    progress: bool = False,
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, int]]:
    """Roll the policy's argmax over every episode: VLN-CE submission entries and collisions per episode."""
    module = policy if isinstance(policy, torch.nn.Module) else None
    was_training = module.training if module is not None else False
    if module is not None:
        module.eval()
    try:
        return rollout_continuous(GreedyPolicyAgent(policy, device), env, episodes, progress=progress)
    finally:
        if module is not None:
            module.train(was_training)


def rollout_continuous(
    agent: Agent, env: ContinuousEnv, episodes: Sequence[Episode], *, progress: bool = False
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, int]]:
    """Roll any agent (a baseline, a greedy policy) over the episodes: submission entries and collisions."""
    b = env.batch_size
    submission: dict[str, list[dict[str, Any]]] = {}
    collisions: dict[str, int] = {}
    for lo in tqdm(range(0, len(episodes), b), desc="eval", unit="batch", disable=not progress):
        chunk = list(episodes[lo : lo + b])
        obs, _ = env.reset(options={"episodes": chunk + [chunk[0]] * (b - len(chunk))})
        agent.begin(obs)
        stopped = np.zeros(b, dtype=bool)
        while not obs["done"].all():
            obs, _, term, _, _ = env.step(agent.act(obs))
            stopped |= term
        for k, record in enumerate(env.trajectories()[: len(chunk)]):
            submission[record["instr_id"]] = vlnce_entries(record["trajectory"], bool(stopped[k]))
            collisions[record["instr_id"]] = int(obs["collisions"][k])
    return submission, collisions


def episode_scores(
    submission: dict[str, list[dict[str, Any]]],
    collisions: dict[str, int],
    episodes: Sequence[Episode],
    env: ContinuousEnv,
) -> list[dict[str, Any]]:
    """Per episode, in ``episodes``' order: ``instr_id`` and the scorer's SR, SPL, nDTW, ..., plus wa,
    collisions, stopped and sr_stop (what :func:`score_rollouts` averages)."""
    maps = getattr(env.backend, "maps", None)
    if maps is None:
        raise ConfigError(f"scoring needs occupancy maps; the backend {type(env.backend).__name__} has none")
    rows: list[dict[str, Any]] = []
    for ep in episodes:
        info = ep.continuous
        if info is None or ep.instr_id not in submission:
            raise ConfigError(f"episode {ep.instr_id!r}: not continuous, or not rolled out")
        positions = np.array([e["position"] for e in submission[ep.instr_id]], dtype=np.float64)  # (T, 3)
        key = (ep.scan, storey_of(habitat_to_matterport(info.start_position)[2]))
        score = score_continuous_episode(maps[key], ep, positions)
        row: dict[str, Any] = {"instr_id": ep.instr_id}
        row.update({k: float(v) for k, v in vars(score).items() if k != "instr_id"})
        row["wa"] = waypoint_accuracy(positions, np.asarray(info.reference_path, dtype=np.float64))
        row["collisions"] = float(collisions.get(ep.instr_id, 0))
        row["stopped"] = float(bool(submission[ep.instr_id][-1]["stop"]))
        row["sr_stop"] = row["sr"] * row["stopped"]
        rows.append(row)
    return rows


def score_rollouts(
    submission: dict[str, list[dict[str, Any]]],
    collisions: dict[str, int],
    episodes: Sequence[Episode],
    env: ContinuousEnv,
    *,
    per_episode: list[dict[str, Any]] | None = None,
) -> dict[str, float]:
    """Mean SR, SPL, nDTW, ... (the scorer's), plus wa, steps and collisions, over the episodes.

    ``per_episode``: :func:`episode_scores` of the same rollouts when the caller has them already."""
    rows = episode_scores(submission, collisions, episodes, env) if per_episode is None else per_episode
    summary = {"num_episodes": float(len(rows))}
    for name in rows[0] if rows else []:
        if name != "instr_id":
            summary[name] = float(np.nanmean([r[name] for r in rows]))
    return summary
