"""Roll a learned policy out in a batched env under a feedback rule, recording what losses need.

Feedback (which action the env receives): ``teacher`` the shortest-path teacher's, ``argmax``
the policy's best, ``sample`` drawn from the policy's softmax, ``dagger`` the teacher's with
probability beta else the policy's best (per step and agent). Random draws come from
``uniforms`` (T_max, B) given by the caller, so a data-parallel shard draws exactly what the
same agents draw in a single process.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from vlnkit.agents.policy import Batch, NavPolicy
from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv, ObservationBuilder, env_class, shortest_path_actions
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes

FEEDBACKS = ("teacher", "argmax", "sample", "dagger")


@dataclass
class Rollout:
    """One batch of B episodes, time-major; T = steps until every agent finished."""

    logits: torch.Tensor  # (T, B, A) action scores, -inf on invalid actions
    targets: torch.Tensor  # (T, B) long, the teacher's action (policy indices)
    actions: torch.Tensor  # (T, B) long, the action the env received
    mask: torch.Tensor  # (T, B) bool, the agent was running at the step's start
    rewards: torch.Tensor  # (T, B) float, metres the distance to the goal shrank
    stopped: torch.Tensor  # (T, B) bool, the agent chose STOP at this step
    distance: torch.Tensor  # (T + 1, B) float, distance to the goal at each observation
    progress: torch.Tensor | None = None  # (T, B) progress-monitor estimates
    values: torch.Tensor | None = None  # (T, B) critic values
    future_logits: torch.Tensor | None = None  # (T, B, k, A)
    aux_loss: torch.Tensor | None = None  # (T, B) the policy's weighted auxiliary losses
    last_value: torch.Tensor | None = None  # (B,) critic value of the final observation
    batches: list[Batch] | None = None  # the T prepared observation batches (when recorded)


def make_env(
    policy: NavPolicy,
    scenes: Scenes,
    scans: Sequence[str],
    batch_size: int,
    *,
    max_steps: int = 0,
    builders: Sequence[ObservationBuilder] = (),
) -> BatchedNavEnv:
    """The env of the policy's action space over ``scans`` (max_steps 0: the env's default)."""
    cls = env_class(policy.action_space)  # the envs registry names the action spaces
    if not issubclass(cls, BatchedNavEnv):
        raise ConfigError(f"policy {policy.name!r}: action_space {policy.action_space!r} is not a "
                          "nav-graph env")
    return cls(scenes, batch_size=batch_size, max_steps=max_steps or None, scans=list(scans),
               builders=builders)


def choose(feedback: str, logits: torch.Tensor, targets: torch.Tensor, u: torch.Tensor,
           beta: float) -> torch.Tensor:
    """(B,) actions under ``feedback`` from logits (B, A), teacher targets (B,), uniforms u (B,)."""
    if feedback == "teacher":
        return targets
    best = logits.argmax(-1)  # (B,)
    if feedback == "argmax":
        return best
    if feedback == "dagger":
        return torch.where(u < beta, targets, best)
    if feedback == "sample":  # inverse CDF, so each agent's draw depends on its own u only
        cdf = torch.softmax(logits.detach().double(), -1).cumsum(-1)  # (B, A)
        drawn = (cdf < u[:, None].double()).sum(-1).clamp(max=logits.shape[-1] - 1)  # (B,)
        valid = torch.isfinite(logits.gather(-1, drawn[:, None])).squeeze(-1)  # round-off guard
        return torch.where(valid, drawn, best)
    raise ConfigError(f"unknown feedback {feedback!r}; known: {', '.join(FEEDBACKS)}")


def step_uniforms(seed: Sequence[int], steps: int, batch: int) -> torch.Tensor:
    """(steps, batch) uniforms from a generator keyed by ``seed`` (e.g. [seed, iteration, phase])."""
    key = int(np.random.SeedSequence(list(seed)).generate_state(1, np.uint64)[0] >> np.uint64(1))
    gen = torch.Generator().manual_seed(key)
    return torch.rand((steps, batch), generator=gen, dtype=torch.float64)


def run_rollout(
    policy: NavPolicy,
    env: BatchedNavEnv,
    episodes: Sequence[Episode],
    feedback: str,
    uniforms: torch.Tensor,
    device: torch.device,
    *,
    beta: float = 1.0,
    record: bool = False,
    bootstrap: bool = False,
) -> Rollout:
    """Run one batch of episodes to the end under ``feedback``; uniforms are (max_steps, B)."""
    obs, info = env.reset(options={"episodes": list(episodes)})
    batch = policy.prepare(obs, device)
    state = policy.start(batch)
    steps: list[dict[str, Any]] = []
    distances = [info["distance"]]
    batches: list[Batch] = []
    while not obs["done"].all():
        if steps:
            batch = policy.prepare(obs, device)
        targets = policy.from_env(shortest_path_actions(env), obs).to(device)  # (B,)
        out = policy.step(batch, state)
        actions = choose(feedback, out.logits, targets, uniforms[len(steps)].to(device), beta)
        mask = ~obs["done"]  # (B,)
        obs, reward, terminated, _, info = env.step(policy.to_env(actions, obs))
        steps.append({"logits": out.logits, "targets": targets, "actions": actions, "out": out,
                      "mask": mask, "reward": reward, "stopped": terminated & mask})
        distances.append(info["distance"])
        state = out.state
        if record:
            batches.append(batch)
    rollout = _stack(steps, distances, device)
    rollout.batches = batches if record else None
    if bootstrap and rollout.values is not None:
        rollout.last_value = _final_value(policy, obs, state, device)
    return rollout


def _final_value(policy: NavPolicy, obs: dict[str, Any], state: Any, device: torch.device
                 ) -> torch.Tensor | None:
    """The critic's (detached) value of the final observation, to bootstrap truncated agents."""
    with torch.no_grad():
        value = policy.step(policy.prepare(obs, device), state).value
    return None if value is None else value.detach()


def _stack(steps: list[dict[str, Any]], distances: list[np.ndarray], device: torch.device) -> Rollout:
    """The recorded steps as time-major tensors."""
    def arr(key: str, dtype: torch.dtype) -> torch.Tensor:
        return torch.from_numpy(np.stack([s[key] for s in steps])).to(device=device, dtype=dtype)

    def opt(name: str) -> torch.Tensor | None:
        found = [getattr(s["out"], name) for s in steps]
        return None if any(f is None for f in found) else torch.stack(found)

    return Rollout(
        logits=torch.stack([s["logits"] for s in steps]),  # (T, B, A)
        targets=torch.stack([s["targets"] for s in steps]),  # (T, B)
        actions=torch.stack([s["actions"] for s in steps]),  # (T, B)
        mask=arr("mask", torch.bool),  # (T, B)
        rewards=arr("reward", torch.float32),  # (T, B)
        stopped=arr("stopped", torch.bool),  # (T, B)
        distance=torch.from_numpy(np.stack(distances)).to(device=device, dtype=torch.float32),  # (T+1, B)
        progress=opt("progress"), values=opt("value"), future_logits=opt("future_logits"),
        aux_loss=opt("aux_loss"),
    )


def teacher_sequences(policy: NavPolicy, env: BatchedNavEnv, episodes: Sequence[Episode]) -> list[list[int]]:
    """The teacher's action sequence (policy indices) of each episode, without running the policy."""
    out: list[list[int]] = []
    b = env.batch_size
    for lo in range(0, len(episodes), b):
        chunk = list(episodes[lo : lo + b])
        obs, _ = env.reset(options={"episodes": chunk + [chunk[0]] * (b - len(chunk))})
        seqs: list[list[int]] = [[] for _ in range(b)]
        while not obs["done"].all():
            teacher = shortest_path_actions(env)
            targets = policy.from_env(teacher, obs).tolist()
            for i in np.flatnonzero(~obs["done"]).tolist():
                seqs[i].append(int(targets[i]))
            obs, _, _, _, _ = env.step(teacher)
        out.extend(seqs[: len(chunk)])
    return out


def module_of(policy: NavPolicy) -> nn.Module:
    """The policy as an ``nn.Module`` (every learned policy is one), or a ConfigError."""
    if not isinstance(policy, nn.Module):
        raise ConfigError(f"policy {getattr(policy, 'name', policy)!r} is not a torch.nn.Module")
    return policy
