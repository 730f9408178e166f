"""Continuous (VLN-CE) imitation: the config, the rollout with look-ahead targets, and the losses.

A rollout runs B episodes in a :class:`~vlnkit.envs.continuous.ContinuousEnv` with egocentric
observations. At every step the Geist (:func:`vlnkit.envs.oracles.geist_targets`) walks a blind
copy of each agent ahead along the oracle (shortest-path or LAW) for I steps; those I actions
are the step's targets (column 0 is the oracle's action now). Then the env executes the
oracle's action (teacher forcing) or, under DAgger, the oracle's with probability beta and else
the policy's argmax. Every step's prepared batch can be recorded for the DAgger aggregate.

Losses (INTUIT-VLNCE, Sec. 3.8; VLN-CE's inflection weighting and progress monitor):
``L = sum_i m_i CE_i + alpha * PM``, where CE_i is the inflection-weighted cross-entropy of
prediction i against target i, each episode's weights normalized to sum to one over its steps;
``m_i = 1 / I`` (the thesis's uniform average) or geometric weights ``m_i ∝ r^i`` normalized to
sum to one (the thesis's proposed fix, m_i > m_{i+1}); PM is the squared error of the progress
estimate against 1 - d_t / d_0 (clipped to [0, 1]), averaged over steps. Inflections are the
steps whose oracle action differs from the previous one; their weight omega is the config's, or
total / inflection steps of the oracle on the data (VLN-CE: 3.2 on R2R-CE).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from vlnkit.agents.policy import Batch, NavPolicy
from vlnkit.config import ConfigBase, option
from vlnkit.datasets.episode import Episode
from vlnkit.envs.egocentric import EgocentricConfig
from vlnkit.envs.oracles import NO_TARGET, ORACLES, STOP, ContinuousOracle, geist_targets
from vlnkit.errors import ConfigError
from vlnkit.training import losses

MODES = ("teacher", "dagger")
WEIGHTINGS = ("uniform", "decay")


@dataclass(frozen=True)
class ContinuousTrainConfig(ConfigBase):
    """How to train a continuous (VLN-CE) policy: oracle, DAgger, intuition weighting, losses, run folder."""

    iterations: int = option(
        200,
        help="Optimizer updates in all (split evenly over the DAgger rounds in mode "
        "dagger), the budget compared rows share.",
    )
    batch_size: int = option(5, help="Episodes per optimizer update (INTUIT-VLNCE: 5).")
    seed: int = option(0, help="Seeds torch, numpy, the episode order and DAgger's draws.")
    lr: float = option(2.5e-4, help="Adam learning rate (VLN-CE: 2.5e-4).")
    init_from: str = option(
        "",
        help="Start a fresh run from this checkpoint's weights (RUN_DIR/checkpoint or a ckpt_N folder "
        "of the same agent and model config), with a fresh optimizer: e.g. DAgger fine-tuning of a "
        "teacher-forced run (INTUIT-VLNCE's fine-tune phase); empty: fresh weights.",
    )
    init_optimizer: bool = option(
        False,
        help="With init_from: also load that checkpoint's Adam state (moments and step counts; the "
        "learning rate stays this config's lr) instead of a fresh Adam.",
    )
    grad_clip: float = option(40.0, help="Clip the gradient to this global L2 norm; 0 disables clipping.")
    oracle: str = option(
        "shortest",
        help="Teacher: shortest (geodesic to the goal) or law (language-aligned waypoints, then the goal).",
    )
    mode: str = option(
        "teacher", help="teacher (teacher forcing) or dagger (beta = P^n at round n, aggregate on disk)."
    )
    dagger_p: float = option(
        0.5,
        help="DAgger's P in (0, 1]: beta = P^n is the chance per step of the oracle's "
        "action (INTUIT-VLNCE: 0.5).",
    )
    dagger_rounds: int = option(
        4, help="DAgger rounds (collect, then iterations / rounds updates on the aggregate)."
    )
    dagger_episodes: int = option(40, help="DAgger: episodes collected per round.")
    dagger_map_gib: float = option(16.0, help="DAgger: LMDB map size in GiB (the file grows as needed).")
    dagger_relabel_stop: float = option(
        0.0,
        help="DAgger collection: a STOP that ends an episode less than this many geodesic metres from "
        "the goal is labelled STOP (3: every STOP the scorer counts a success); 0 keeps the oracle's "
        "label, which says STOP only at the goal itself.",
    )
    intuition_weighting: str = option(
        "uniform",
        help="Weights m_i of the I predictions: uniform (1/I, the "
        "thesis) or decay (geometric, m_i > m_{i+1}).",
    )
    intuition_decay: float = option(0.5, help="decay: the ratio m_{i+1} / m_i, in (0, 1).")
    progress_weight: float = option(1.0, help="alpha, weight of the progress-monitor loss (VLN-CE: 1.0).")
    inflection_coef: float = option(
        0.0,
        help="omega at inflection steps; 0 computes it from the oracle on the "
        "training episodes (VLN-CE: 3.2 on R2R-CE); 1 turns weighting off.",
    )
    max_steps: int = option(
        500, help="Actions per episode before truncation, training and evaluation (VLN-CE: 500)."
    )
    eval_every: int = option(
        0,
        help="Evaluate on the validation episodes every this many updates and keep the best "
        "checkpoint by their SPL as ``checkpoint``; 0 never (``checkpoint`` is the latest).",
    )
    eval_episodes: int = option(
        0, help="Evaluate on this many validation episodes, evenly spaced over the file; 0 all."
    )
    checkpoint_every: int = option(50, help="Write a checkpoint every this many updates (and at the last).")
    keep_checkpoints: int = option(2, help="Checkpoints kept (the best one as well).")
    progress_bar: bool = option(True, help="Show a progress bar.")
    cpu_threads: int = option(1, help="Torch CPU threads (0 keeps torch's default).")
    egocentric: EgocentricConfig = option(
        factory=EgocentricConfig, help="rendering, encoding and caching of views"
    )

    def validate(self) -> None:
        for name in (
            "iterations",
            "batch_size",
            "dagger_rounds",
            "dagger_episodes",
            "checkpoint_every",
            "keep_checkpoints",
            "max_steps",
        ):
            if not getattr(self, name) >= 1:
                self.fail(name, "an integer >= 1", getattr(self, name))
        self.check_above_zero("lr", "dagger_map_gib")
        for name in (
            "grad_clip",
            "dagger_relabel_stop",
            "progress_weight",
            "inflection_coef",
            "eval_every",
            "eval_episodes",
            "cpu_threads",
        ):
            if not getattr(self, name) >= 0:
                self.fail(name, "a number >= 0", getattr(self, name))
        if self.init_optimizer and not self.init_from:
            self.fail("init_optimizer", "false unless init_from names a checkpoint", self.init_optimizer)
        self.check_choice("oracle", ORACLES)
        self.check_choice("mode", MODES)
        self.check_choice("intuition_weighting", WEIGHTINGS)
        if not 0 < self.dagger_p <= 1:
            self.fail("dagger_p", "P in (0, 1]", self.dagger_p)
        if not 0 < self.intuition_decay < 1:
            self.fail("intuition_decay", "a ratio in (0, 1)", self.intuition_decay)
        if self.mode == "dagger" and self.iterations < self.dagger_rounds:
            self.fail(
                "iterations", f"at least dagger_rounds ({self.dagger_rounds}) in mode dagger", self.iterations
            )


def intuition_weights(steps: int, weighting: str, decay: float) -> torch.Tensor:
    """(I,) m_i summing to one: uniform 1/I, or geometric decay**i normalized."""
    if steps < 1:
        raise ConfigError(f"intuition steps: expected I >= 1, got {steps!r}")
    if weighting == "uniform":
        return torch.full((steps,), 1.0 / steps)
    if weighting != "decay":
        raise ConfigError(f"intuition_weighting: expected one of {', '.join(WEIGHTINGS)}, got {weighting!r}")
    m = decay ** torch.arange(steps, dtype=torch.float32)  # (I,)
    return m / m.sum()


@dataclass
class ContinuousRollout:
    """One batch, time-major: logits of all I heads, look-ahead targets, mask, distances."""

    logits: torch.Tensor  # (T, B, I, 4) scores of the current and I - 1 future actions
    targets: torch.Tensor  # (T, B, I) long look-ahead targets (NO_TARGET past the copy's STOP)
    mask: torch.Tensor  # (T, B) bool, the agent was running at the step's start
    distance: torch.Tensor  # (T + 1, B) geodesic metres to the goal at each observation
    progress: torch.Tensor | None  # (T, B) progress estimates
    batches: list[Batch] | None = None  # the T prepared batches (recorded for DAgger)
    relabelled: np.ndarray | None = None  # (B,) bool, the episode's final STOP was relabelled STOP


def all_logits(out: Any) -> torch.Tensor:
    """(B, I, 4) from a StepOutput: the current logits, then the future ones when predicted."""
    now = out.logits[:, None]  # (B, 1, 4)
    return now if out.future_logits is None else torch.cat([now, out.future_logits], 1)


def run_continuous_rollout(
    policy: NavPolicy,
    env: Any,
    oracle: ContinuousOracle,
    episodes: Sequence[Episode],
    *,
    steps: int,
    beta: float,
    rng: np.random.Generator,
    device: torch.device,
    record: bool = False,
    relabel_stop: float = 0.0,
) -> ContinuousRollout:
    """Roll B episodes out: Geist targets; the oracle's action with probability beta, else the argmax.

    With ``relabel_stop`` > 0, a step whose action is STOP less than that many geodesic metres
    from the goal is labelled STOP (see :func:`relabel_stops`)."""
    obs, info = env.reset(options={"episodes": list(episodes)})
    progress = oracle.start(episodes)
    batch = policy.prepare(obs, device)
    state = policy.start(batch)
    rows: list[dict[str, Any]] = []
    distances, batches = [info["distance"]], []
    relabelled = np.zeros(len(episodes), dtype=bool)  # (B,)
    while not obs["done"].all():
        if rows:
            batch = policy.prepare(obs, device)
        targets = geist_targets(env, oracle, obs, progress, steps)  # (B, I)
        out = policy.step(batch, state)
        teacher = np.where(targets[:, 0] == NO_TARGET, STOP, targets[:, 0])  # (B,)
        take = rng.random(len(teacher)) < beta  # (B,)
        actions = np.where(take, teacher, policy.to_env(out.logits.argmax(-1), obs))  # (B,)
        mask = ~obs["done"]  # (B,)
        if relabel_stop > 0:
            targets, hit = relabel_stops(targets, actions, distances[-1], mask, relabel_stop)
            relabelled |= hit
        obs, _, _, _, info = env.step(actions)
        progress = oracle.advance(np.asarray(obs["position"])[:, :2], progress)
        rows.append(
            {
                "logits": all_logits(out),
                "targets": torch.from_numpy(targets),
                "mask": mask,
                "progress": out.progress,
            }
        )
        distances.append(info["distance"])
        state = out.state
        if record:
            batches.append(batch)
    prog = [r["progress"] for r in rows]
    return ContinuousRollout(
        logits=torch.stack([r["logits"] for r in rows]),  # (T, B, I, 4)
        targets=torch.stack([r["targets"] for r in rows]).to(device),  # (T, B, I)
        mask=torch.from_numpy(np.stack([r["mask"] for r in rows])).to(device),  # (T, B)
        distance=torch.from_numpy(np.stack(distances)).float().to(device),  # (T + 1, B)
        progress=None if any(p is None for p in prog) else torch.stack(prog),  # (T, B)
        batches=batches if record else None,
        relabelled=relabelled,
    )


def relabel_stops(
    targets: np.ndarray, actions: np.ndarray, distance: np.ndarray, running: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """(B, I) targets with STOP, then NO_TARGET, for the running agents that STOP less than ``radius``
    geodesic metres from the goal; and the (B,) bool of the agents whose label this changed (the
    oracle's own STOP at the goal is labelled STOP already).

    The oracle says STOP only at the goal, so without this a policy's STOP inside the success
    radius, a success by the scorer, is labelled "keep walking" in the DAgger aggregate. A nan
    distance (unknown) is never relabelled."""
    with np.errstate(invalid="ignore"):
        hit = running & (actions == STOP) & (np.asarray(distance, dtype=np.float64) < radius)  # (B,)
    out = targets.copy()
    out[hit, 0] = STOP
    out[hit, 1:] = NO_TARGET
    return out, hit & (targets[:, 0] != STOP)


def intuition_loss(
    logits: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor, m: torch.Tensor, omega: float
) -> torch.Tensor:
    """sum_i m_i * (per-episode normalized, inflection-weighted CE of head i), summed over episodes."""
    return (head_losses(logits, targets, mask, omega) * m.to(logits.device)).sum()


def head_losses(
    logits: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor, omega: float
) -> torch.Tensor:
    """(I,) the per-episode normalized, inflection-weighted CE of each head, summed over episodes."""
    inflect = losses.inflection_weights(targets[..., 0].clamp(min=0), mask, omega)  # (T, B)
    norm = inflect / inflect.sum(0, keepdim=True).clamp(min=1e-6)  # (T, B) sums to 1 per episode
    t = targets.masked_fill(~mask[..., None], losses.IGNORE)  # (T, B, I)
    ce = torch.nn.functional.cross_entropy(
        logits.flatten(0, 2), t.flatten(), ignore_index=losses.IGNORE, reduction="none"
    ).view(t.shape)  # (T, B, I)
    return (ce * norm[..., None]).sum((0, 1))  # (I,)


def continuous_loss(
    roll: ContinuousRollout, config: ContinuousTrainConfig, omega: float
) -> tuple[torch.Tensor, dict[str, float]]:
    """The action loss plus alpha * PM, as means over the batch's episodes; and their stats."""
    b = roll.mask.shape[1]
    m = intuition_weights(roll.logits.shape[2], config.intuition_weighting, config.intuition_decay)
    heads = head_losses(roll.logits, roll.targets, roll.mask, omega) / b  # (I,)
    action = (heads * m.to(heads.device)).sum()
    # action_now: head 0 (the action taken now), comparable across I
    stats = {"action": float(action.detach()), "action_now": float(heads[0].detach())}
    total = action
    if config.progress_weight > 0 and roll.progress is not None:
        target = losses.progress_targets(roll.distance[:-1], roll.distance[0])  # (T, B)
        pm = losses.progress_loss(roll.progress, target, roll.mask) / roll.mask.sum().clamp(min=1)
        total = total + config.progress_weight * pm
        stats["progress"] = float(pm.detach())
    stats["loss"] = float(total.detach())
    return total, stats
