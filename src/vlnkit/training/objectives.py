"""The training objective of one iteration's shard: the module that DDP wraps.

``Objective.forward("online", episodes, iteration)`` rolls the shard out (IL under the
configured feedback, plus a sampled A2C rollout when ``rl_weight > 0``) and returns the loss;
``forward("replay", records)`` is DAgger's teacher-forced pass over recorded episodes. Losses
are sums over steps divided by the number of episodes of the *global* batch and multiplied by
the world size, so DDP's gradient average equals the single-process gradient.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from vlnkit.agents.policy import NavPolicy
from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv
from vlnkit.errors import ConfigError, NonFiniteLossError
from vlnkit.training import losses
from vlnkit.training.config import TrainConfig
from vlnkit.training.dagger import Record, replay_rollout
from vlnkit.training.rollouts import Rollout, run_rollout, step_uniforms

Stats = dict[str, float]
# Stats that are losses (or a gradient norm), in the order a non-finite one is reported: the parts
# first, so the message names the loss that went bad rather than the total it spoiled.
LOSS_NAMES = ("il", "progress", "future", "aux", "rl_policy", "rl_critic", "rl_entropy", "loss", "grad_norm")


def check_finite_losses(stats: Stats, iteration: int) -> None:
    """Raise NonFiniteLossError naming the iteration and the first NaN/infinite loss in ``stats``."""
    names = [n for n in LOSS_NAMES if n in stats] + sorted(
        k for k in stats if k.startswith("rl_") and k not in LOSS_NAMES)
    for name in names:
        if not math.isfinite(stats[name]):
            what = "gradient norm" if name == "grad_norm" else f"{name!r} loss"
            raise NonFiniteLossError(
                f"iteration {iteration}: the {what} is {stats[name]}; training stopped before this "
                "iteration's update and before any checkpoint of it (check the features for NaN/inf, "
                "or lower --lr); the last checkpoint is unchanged")


@dataclass
class Shard:
    """Where this process's agents sit in the global batch."""

    offset: int  # index of this shard's first agent in the global batch
    size: int  # agents in this shard (the env's batch size)
    global_size: int  # agents in the global batch
    world_size: int  # processes sharing the global batch

    @property
    def scale(self) -> float:
        """Factor that turns a shard's summed loss into its share of the global mean."""
        return self.world_size / self.global_size


def imitation_loss(roll: Rollout, config: TrainConfig, inflection_coef: float) -> tuple[torch.Tensor, Stats]:
    """Cross-entropy vs the teacher plus the enabled auxiliary losses (sums over steps)."""
    weights = None
    if config.inflection:
        weights = losses.inflection_weights(roll.targets, roll.mask, inflection_coef)  # (T, B)
    ce = losses.masked_cross_entropy(roll.logits, roll.targets, roll.mask, weights)
    total = config.il_weight * ce
    stats = {"il": float(ce.detach())}
    if config.progress_weight > 0:
        if roll.progress is None:
            raise ConfigError("TrainConfig.progress_weight > 0, but the policy returns no progress")
        target = losses.progress_targets(roll.distance[:-1], roll.distance[0])  # (T, B)
        pm = losses.progress_loss(roll.progress, target, roll.mask)
        total = total + config.progress_weight * pm
        stats["progress"] = float(pm.detach())
    if config.future_weight > 0:
        if roll.future_logits is None:
            raise ConfigError("TrainConfig.future_weight > 0, but the policy returns no future_logits")
        future = losses.future_targets(roll.targets, roll.mask, roll.future_logits.shape[2])  # (T, B, k)
        fa = losses.future_action_loss(roll.future_logits, future)
        total = total + config.future_weight * fa
        stats["future"] = float(fa.detach())
    if roll.aux_loss is not None:  # the policy's own auxiliary losses (weighted by its config)
        aux = (roll.aux_loss * roll.mask).sum()  # summed over steps, as the other losses
        total = total + aux
        stats["aux"] = float(aux.detach())
    return total, stats


def a2c_objective(roll: Rollout, config: TrainConfig) -> tuple[torch.Tensor, Stats]:
    """EnvDrop's A2C on a sampled rollout: distance-reduction reward plus the stop bonus."""
    if roll.values is None:
        raise ConfigError("TrainConfig.rl_weight > 0, but the policy returns no value (critic)")
    rewards = losses.stop_rewards(roll.rewards, roll.stopped, roll.distance[1:], config.success_bonus,
                                  config.success_distance)  # (T, B)
    stopped_ever = roll.stopped.any(0)  # (B,)
    last = roll.last_value if roll.last_value is not None else torch.zeros_like(roll.values[0])
    bootstrap = torch.where(stopped_ever, torch.zeros_like(last), last)  # (B,)
    returns = losses.discounted_returns(rewards, roll.mask, bootstrap, config.gamma)  # (T, B)
    loss, parts = losses.a2c_loss(roll.logits, roll.actions, roll.values, returns, roll.mask,
                                  config.value_weight, config.entropy_weight)
    stats = {f"rl_{k}": float(v) for k, v in parts.items()}
    stats["reward"] = float((rewards * roll.mask).sum().detach())
    return loss, stats


class Objective(nn.Module):
    """One shard's loss for an iteration; wraps the policy so DDP can wrap this module."""

    def __init__(self, policy: NavPolicy, env: BatchedNavEnv, config: TrainConfig, shard: Shard,
                 device: torch.device, inflection_coef: float = 1.0) -> None:
        super().__init__()
        self.policy = policy
        self.env = env
        self.config = config
        self.shard = shard
        self.device = device
        self.inflection_coef = inflection_coef

    def forward(self, kind: str, *args: Any) -> tuple[torch.Tensor, Stats]:
        """``("online", episodes, iteration)`` or ``("replay", records)``: (scaled loss, stats)."""
        if kind == "online":
            return self.online(*args)
        if kind == "replay":
            return self.replay(*args)
        raise ConfigError(f"Objective: unknown kind {kind!r}; known: online, replay")

    def uniforms(self, iteration: int, phase: int) -> torch.Tensor:
        """This shard's columns of the global batch's (max_steps, B) draws of one rollout."""
        steps = self.env.unwrapped.config.max_steps
        u = step_uniforms([self.config.seed, iteration, phase], steps, self.shard.global_size)
        return u[:, self.shard.offset : self.shard.offset + self.shard.size]

    def online(self, episodes: Sequence[Episode], iteration: int) -> tuple[torch.Tensor, Stats]:
        """IL under the configured feedback, plus A2C on a sampled rollout when enabled."""
        total = torch.zeros((), device=self.device)
        stats: Stats = {}
        if self.config.il_weight > 0 or self.config.progress_weight > 0 or self.config.future_weight > 0:
            roll = run_rollout(self.policy, self.env, episodes, self.config.mode, self.uniforms(iteration, 0),
                               self.device)
            total, stats = imitation_loss(roll, self.config, self.inflection_coef)
            stats["steps"] = float(roll.mask.sum())
        if self.config.rl_weight > 0:
            roll = run_rollout(self.policy, self.env, episodes, "sample", self.uniforms(iteration, 1),
                               self.device, bootstrap=True)
            rl, rl_stats = a2c_objective(roll, self.config)
            total = total + self.config.rl_weight * rl
            stats.update(rl_stats)
        return self._scaled(total, stats)

    def replay(self, records: Sequence[Record]) -> tuple[torch.Tensor, Stats]:
        """DAgger's imitation loss over a teacher-forced replay of recorded episodes."""
        roll = replay_rollout(self.policy, records, self.device)
        loss, stats = imitation_loss(roll, self.config, self.inflection_coef)
        stats["steps"] = float(roll.mask.sum())
        return self._scaled(loss, stats)

    def _scaled(
        self, total: torch.Tensor, stats: Stats, means: Collection[str] = ()
    ) -> tuple[torch.Tensor, Stats]:
        """The loss scaled for DDP's average; stats as this shard's share of per-episode means.

        ``means`` names stats that are already means (not per-episode sums): each shard gives
        ``1 / world_size`` of its own, so the shards' sum is their average.
        """
        per_episode = {
            k: v / (self.shard.world_size if k in means else self.shard.global_size) for k, v in stats.items()
        }
        per_episode["loss"] = float(total.detach()) / self.shard.global_size
        return total * self.shard.scale, per_episode
