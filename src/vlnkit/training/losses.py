"""Training losses as pure functions of tensors laid out time-major: (T, B, ...).

``mask`` (T, B) marks the steps an agent was still running. Every loss returns a *sum* over
the masked steps; the caller divides by the number of episodes of the global batch, so a
data-parallel shard's share adds up exactly to the single-process loss.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
import torch.nn.functional as F

IGNORE = -100  # target index that cross-entropy skips


def masked_cross_entropy(
    logits: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Sum over masked steps of the (optionally weighted) cross-entropy of logits (T, B, A)."""
    t = targets.masked_fill(~mask, IGNORE)  # (T, B)
    ce = F.cross_entropy(logits.flatten(0, 1), t.flatten(), ignore_index=IGNORE, reduction="none")  # (T*B,)
    if weights is not None:
        ce = ce * weights.flatten()
    return ce.sum()


def progress_targets(distance: torch.Tensor, start_distance: torch.Tensor) -> torch.Tensor:
    """(T, B) normalized progress 1 - d_t / d_0, clipped to [0, 1] (1 where d_0 is 0)."""
    d0 = start_distance[None, :]  # (1, B)
    ratio = torch.where(d0 > 0, distance / d0.clamp(min=1e-6), torch.zeros_like(distance))  # (T, B)
    return (1.0 - ratio).clamp(0.0, 1.0)


def progress_loss(progress: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum over masked steps of the squared error of the progress monitor (T, B)."""
    return torch.where(mask, (progress - targets) ** 2, torch.zeros_like(progress)).sum()


def inflections(targets: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(T, B) bool: masked steps whose teacher action differs from the previous one (t = 0 counts)."""
    change = torch.ones_like(mask)  # (T, B)
    change[1:] = targets[1:] != targets[:-1]
    return change & mask


def inflection_weights(targets: torch.Tensor, mask: torch.Tensor, coef: float) -> torch.Tensor:
    """(T, B) VLN-CE's step weights: ``coef`` at inflections, 1 elsewhere, 0 off the mask."""
    hit = inflections(targets, mask)  # (T, B)
    return torch.where(hit, coef, 1.0) * mask


def inflection_counts(sequence: Sequence[int]) -> tuple[int, int]:
    """(steps, inflection steps) of one teacher action sequence; the first step is an inflection."""
    changes = sum(1 for a, b in zip(sequence[1:], sequence[:-1], strict=True) if a != b)
    return len(sequence), (1 + changes) if sequence else 0


def inflection_coefficient(sequences: Iterable[Sequence[int]]) -> float:
    """VLN-CE's ``inflection_weight_coef``: total steps / inflection steps over a dataset."""
    total = changed = 0
    for seq in sequences:
        steps, hits = inflection_counts(seq)
        total, changed = total + steps, changed + hits
    return total / changed if changed else 1.0


def future_targets(targets: torch.Tensor, mask: torch.Tensor, k: int) -> torch.Tensor:
    """(T, B, k): the teacher's action j + 1 steps later, IGNORE past the end of an episode."""
    n = targets.shape[0]
    out = torch.full((*targets.shape, k), IGNORE, dtype=torch.long, device=targets.device)  # (T, B, k)
    for j in range(k):
        later = targets[j + 1 :].masked_fill(~mask[j + 1 :], IGNORE)  # (T-j-1, B)
        out[: max(n - j - 1, 0), :, j] = later
    return out.masked_fill(~mask[..., None], IGNORE)


def future_action_loss(future_logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Sum of the cross-entropy of future_logits (T, B, k, A) against targets (T, B, k).

    Targets the head scores -inf (an action index it deems invalid now, e.g. a candidate slot
    that only exists later) are skipped, as are IGNORE targets.
    """
    flat = targets.flatten()  # (T*B*k,)
    scored = future_logits.flatten(0, 2).gather(-1, flat.clamp(min=0)[:, None]).squeeze(-1)  # (T*B*k,)
    flat = flat.masked_fill(~torch.isfinite(scored), IGNORE)
    ce = F.cross_entropy(future_logits.flatten(0, 2), flat, ignore_index=IGNORE, reduction="none")
    return ce.sum()


def stop_rewards(
    rewards: torch.Tensor, stopped: torch.Tensor, final_distance: torch.Tensor, bonus: float, radius: float
) -> torch.Tensor:
    """(T, B) rewards plus EnvDrop's success bonus: +bonus on STOP within ``radius``, -bonus elsewhere."""
    signed = torch.where(final_distance < radius, bonus, -bonus)  # (T, B)
    return rewards + torch.where(stopped, signed, torch.zeros_like(rewards))


def discounted_returns(
    rewards: torch.Tensor, mask: torch.Tensor, bootstrap: torch.Tensor, gamma: float
) -> torch.Tensor:
    """(T, B) returns R_t = r_t + gamma R_{t+1} over each agent's steps, R after its last = bootstrap."""
    out = torch.zeros_like(rewards)  # (T, B)
    running = bootstrap  # (B,) value after the last step: 0 for agents that stopped
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = torch.where(mask[t], rewards[t] + gamma * running, running)
        out[t] = running
    return out * mask


def masked_entropy(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum over masked steps of the policy's entropy (-inf logits contribute 0)."""
    logp = F.log_softmax(logits, dim=-1)  # (T, B, A)
    logp = logp.masked_fill(~torch.isfinite(logp), 0.0)  # no 0 * -inf, in the forward or the backward
    plogp = logp.exp() * logp * torch.isfinite(logits)  # (T, B, A)
    return torch.where(mask, -plogp.sum(-1), torch.zeros_like(mask, dtype=logits.dtype)).sum()


def a2c_loss(
    logits: torch.Tensor,
    actions: torch.Tensor,
    values: torch.Tensor,
    returns: torch.Tensor,
    mask: torch.Tensor,
    value_weight: float,
    entropy_weight: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Advantage actor-critic: -log pi(a) (R - V) + value_weight (R - V)^2 - entropy_weight H, summed."""
    logp = F.log_softmax(logits, dim=-1).gather(-1, actions[..., None]).squeeze(-1)  # (T, B)
    advantage = (returns - values).detach()  # (T, B)
    zero = torch.zeros_like(values)
    policy = -torch.where(mask, logp * advantage, zero).sum()
    critic = torch.where(mask, (returns - values) ** 2, zero).sum()
    entropy = masked_entropy(logits, mask)
    total = policy + value_weight * critic - entropy_weight * entropy
    return total, {"policy": policy.detach(), "critic": critic.detach(), "entropy": entropy.detach()}
