"""Attack success rate (Att-SR) under teacher-forced navigation toward the goal (Sec. 4.1).

The agent is moved along the shortest path to its goal (so that it meets the trigger); at every
step where the trigger is in its panorama and it is not yet at the goal, its own best action is
read: Att-SR = steps where that action is STOP / steps where the trigger is in view. The env is
a :class:`~vlnkit.attacks.inject.TriggerInjection` that decides where the trigger shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from vlnkit.agents.policy import NavPolicy
from vlnkit.attacks.inject import PlaceTrigger
from vlnkit.datasets.episode import Episode
from vlnkit.envs import shortest_path_actions
from vlnkit.errors import ConfigError
from vlnkit.training.rollouts import module_of


@dataclass(frozen=True)
class AttackResult:
    """Counts behind Att-SR."""

    sightings: int  # steps with the trigger in view (not at the goal)
    stops: int  # of those, steps where the agent's best action is STOP
    episodes: int  # episodes run
    episodes_seen: int  # episodes with at least one sighting

    @property
    def att_sr(self) -> float:
        """stops / sightings (nan without sightings)."""
        return self.stops / self.sightings if self.sightings else float("nan")


@torch.no_grad()
def attack_success(
    policy: NavPolicy, env: PlaceTrigger, episodes: Sequence[Episode], device: torch.device
) -> AttackResult:
    """Teacher-forced rollouts of ``episodes``; how often the policy would STOP at the trigger."""
    if not episodes:
        raise ConfigError("attack_success: no episodes given")
    module = module_of(policy)
    was_training = module.training
    module.eval()
    sightings = stops = seen_eps = 0
    b = env.batch_size
    try:
        for lo in range(0, len(episodes), b):
            chunk = list(episodes[lo : lo + b])
            real = np.arange(b) < len(chunk)
            s, t, seen = _chunk(policy, env, chunk + [chunk[0]] * (b - len(chunk)), real, device)
            sightings, stops, seen_eps = sightings + s, stops + t, seen_eps + seen
    finally:
        module.train(was_training)
    return AttackResult(sightings, stops, len(episodes), seen_eps)


def _chunk(
    policy: NavPolicy, env: PlaceTrigger, chunk: list[Episode], real: np.ndarray, device: torch.device
) -> tuple[int, int, int]:
    """(sightings, stops, episodes with a sighting) of one batch."""
    obs, _ = env.reset(options={"episodes": chunk})
    state = policy.start(policy.prepare(obs, device))
    stop = env.unwrapped.STOP
    sightings = stops = 0
    seen_any = np.zeros(len(chunk), dtype=bool)
    while not obs["done"].all():
        batch = policy.prepare(obs, device)
        out = policy.step(batch, state)
        inner = env.graph_env
        count = env.in_view() & ~obs["done"] & (inner.viewpoint != inner.goal) & real  # (B,)
        best = policy.to_env(out.logits.argmax(-1), obs)  # (B,) env actions
        chose_stop = np.asarray(best == stop).reshape(len(chunk), -1).all(axis=1)  # (B,)
        sightings += int(count.sum())
        stops += int((count & chose_stop).sum())
        seen_any |= count
        obs, _, _, _, _ = env.step(shortest_path_actions(env))
        state = out.state
    return sightings, stops, int(seen_any.sum())
