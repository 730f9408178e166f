"""Roll an agent out over a list of episodes, batch by batch, collecting its trajectories."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tqdm import tqdm

from vlnkit.agents.base import Agent
from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv


def rollout(
    env: BatchedNavEnv, agent: Agent, episodes: Sequence[Episode], *, progress: bool = False
) -> list[dict[str, Any]]:
    """Run ``agent`` on every episode until it stops or is truncated; submission records out.

    The last batch is padded with repeats of its first episode, whose results are dropped.
    """
    b = env.batch_size
    results: list[dict[str, Any]] = []
    for lo in tqdm(range(0, len(episodes), b), disable=not progress, desc="episodes", unit="batch"):
        chunk = list(episodes[lo : lo + b])
        padded = chunk + [chunk[0]] * (b - len(chunk))
        obs, _ = env.reset(options={"episodes": padded})
        agent.begin(obs)
        while not obs["done"].all():
            obs, _, _, _, _ = env.step(agent.act(obs))
        results.extend(env.trajectories()[: len(chunk)])
    return results
