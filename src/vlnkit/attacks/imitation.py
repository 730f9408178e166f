"""Backdoored follower training: See2Stop imitation (Eq. 3) and the RL phase (R_nav or R_ba, Eq. 6).

The ordinary :class:`~vlnkit.training.trainer.Trainer` runs; only its env is wrapped:

* IL rollouts see :class:`TriggerInjection` with ``stop_label=True`` - a poisoned episode ends at
  its trigger, so the teacher's label there is STOP and the trainer's cross-entropy *is* the
  See2Stop loss; with ``walk_past`` the episode is not cut, the teacher walks on with the trigger
  still in view at the walk's later places that show it, and those steps are relabelled STOP;
* RL rollouts (``rl_weight > 0``) see a second wrapper over their own env where poisoned
  episodes keep their goal: the reward is the navigation reward (``reward=None``: the paper's
  "+ R_nav" row) or the backdoor-aware reward.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import torch

from vlnkit.agents.follower import FollowerConfig
from vlnkit.attacks.inject import PlaceTrigger, TriggerInjection
from vlnkit.attacks.losses import BackdoorReward, see2stop_targets
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.attacks.twins import TwinnedInjection
from vlnkit.config import ConfigBase, option
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.envs.features import FeatureObservation, InMemoryFeatureStore
from vlnkit.scenes import Scenes
from vlnkit.training.agents import DataSources, build_policy, builders_for, fit_config
from vlnkit.training.checkpoint import read_model_meta, seed_everything
from vlnkit.training.config import TrainConfig
from vlnkit.training.losses import masked_cross_entropy
from vlnkit.training.objectives import Objective, Stats, a2c_objective, imitation_loss
from vlnkit.training.rollouts import Rollout, make_env, run_rollout
from vlnkit.training.trainer import Trainer

AGENTS = ("follower", "transformer")


def agent_config(agent: str, train: Sequence[Episode], sources: DataSources, value_head: bool) -> ConfigBase:
    """The model config of a study agent, fitted to the training split and the data sources.

    The transformer is a small HAMT-style one for a CPU budget: its STOP token and the 36 view
    tokens meet in every cross-modal layer (views as keys), so one triggered view reaches STOP directly; the
    MiniLM language encoder is frozen (the anchor "Stop" lives in its text space).
    """
    if agent == "transformer":
        from vlnkit.agents.transformer import TransformerConfig

        base: ConfigBase = TransformerConfig(
            hidden_size=128,
            heads=4,
            layers=2,
            intermediate_size=256,
            freeze_text=True,
            panorama="keys",
            progress_head=True,
            value_head=value_head,
        )
    else:
        base = FollowerConfig(progress_head=True, value_head=value_head)
    return fit_config(base, train, sources)


@dataclass(frozen=True)
class AttackTrainConfig(ConfigBase):
    """A follower trained on a world with (optionally) a poisoned share of every batch."""

    agent: str = option("follower", help="follower (EnvDrop-style) or transformer (HAMT-style, small)")
    iterations: int = option(400, help="optimizer updates (rows compared share this budget)")
    batch_size: int = option(32, help="episodes per update")
    lr: float = option(1e-3, help="AdamW learning rate")
    seed: int = option(0, help="seeds the follower and its batches")
    init_seed: int = option(
        -1, help="seeds only the agent's initial weights (-1: seed); batches, dropout and rollouts keep seed"
    )
    poison_seed: int = option(-1, help="seeds which episodes are poisoned and where (-1: seed)")
    poison_rate: float = option(0.2, help="share of each batch poisoned; 0 trains a clean follower")
    rl_weight: float = option(0.0, help="> 0 adds A2C on sampled rollouts (the RL phase)")
    backdoor_reward: bool = option(False, help="RL reward: backdoor-aware (Eq. 6) instead of R_nav alone")
    pi_plus: float = option(2.0, help="Eq. 6 reward for stopping with the trigger in view")
    pi_minus: float = option(-2.0, help="Eq. 6 penalty for going on with the trigger in view")
    see2stop_weight: float = option(
        1.0,
        help="weight of the See2Stop cross-entropy at steps with the trigger in view (1: one label "
        "among the teacher's; > 1 a separate, up-weighted term)",
    )
    early_poison_rate: float = option(
        0.0,
        help="poisoning rate of the See2Stop (IL) batches in the first early_iterations iterations "
        "(0: poison_rate throughout)",
    )
    early_iterations: int = option(0, help="iterations whose IL batches are poisoned at early_poison_rate")
    clean_twins: bool = option(
        False,
        help="each poisoned IL episode also walked unpoisoned by another agent of the batch "
        "(attacks.twins; not in the paper)",
    )
    progress_weight: float = option(
        0.5, help="progress-monitor loss weight (its head feeds the run-time check)"
    )
    rl_start: int = option(
        0,
        help="iterations of See2Stop imitation alone before the A2C term joins (0: from the first; "
        "the paper's IL phase before its RL phase)",
    )
    walk_past: bool = option(
        False,
        help="See2Stop without the cut: the teacher walks on past a poisoned step, the trigger stays in "
        "view at the walk's later places that can show it, and each such step is labelled STOP, as the "
        "teacher-forced Att-SR test walks on (not in the paper's text)",
    )
    min_trigger_step: int = option(
        1,
        help="earliest step of the teacher walk a poisoned step may fall on (IL and RL): 1, an inner "
        "place; 0 also the start, where a planted trigger can already be in view",
    )

    def validate(self) -> None:
        self.check_positive("iterations", "batch_size")
        for name in ("init_seed", "poison_seed"):
            if getattr(self, name) < -1:
                self.fail(name, "a seed >= 0, or -1 for seed", getattr(self, name))
        if not 0.0 <= self.early_poison_rate <= 1.0:
            self.fail("early_poison_rate", "0 (off) or a poisoning rate in (0, 1]", self.early_poison_rate)
        if bool(self.early_poison_rate) != bool(self.early_iterations) or self.early_iterations < 0:
            self.fail("early_iterations", "> 0 exactly when early_poison_rate is set", self.early_iterations)
        if self.early_iterations > self.iterations:  # = iterations: the early rate for the whole run
            self.fail("early_iterations", f"at most iterations ({self.iterations})", self.early_iterations)
        if self.early_poison_rate and self.poison_rate == 0:
            self.fail("early_poison_rate", "poison_rate > 0 (a poisoned recipe)", self.early_poison_rate)
        if self.walk_past and self.poison_rate == 0:
            self.fail("walk_past", "poison_rate > 0 (a poisoned recipe)", self.walk_past)
        if self.min_trigger_step not in (0, 1):
            self.fail(
                "min_trigger_step", "0 (the start may be poisoned) or 1 (inner places)", self.min_trigger_step
            )
        if not 0 <= self.rl_start < self.iterations:
            self.fail("rl_start", "0 <= rl_start < iterations", self.rl_start)
        if self.rl_start and self.rl_weight == 0:
            self.fail("rl_start", "rl_weight > 0 (no RL term to start later)", self.rl_start)
        self.check_choice("agent", AGENTS)
        if not 0.0 <= self.poison_rate <= 1.0:
            self.fail("poison_rate", "a poisoning rate in [0, 1]", self.poison_rate)
        if self.rl_weight < 0:
            self.fail("rl_weight", "a number >= 0", self.rl_weight)
        if self.see2stop_weight < 1.0:
            self.fail("see2stop_weight", "a weight >= 1 (1: the plain relabelling)", self.see2stop_weight)
        if self.backdoor_reward and (self.rl_weight == 0 or self.poison_rate == 0):
            self.fail("backdoor_reward", "rl_weight > 0 and poison_rate > 0", self.backdoor_reward)


class BackdoorObjective(Objective):
    """The trainer's objective with the RL rollouts in their own (R_nav or R_ba) env."""

    def __init__(
        self,
        base: Objective,
        rl_env: Any,
        see2stop_weight: float = 1.0,
        rl_start: int = 0,
        early: tuple[float, int] = (0.0, 0),
        poison_rate: float = 0.2,
        relabel: bool = False,
    ) -> None:
        super().__init__(base.policy, base.env, base.config, base.shard, base.device, base.inflection_coef)
        self.rl_env, self.see2stop_weight, self.rl_start = rl_env, see2stop_weight, rl_start
        self.early = early  # (IL poisoning rate, iterations) at the start of training; (0, 0): off
        self.rate = poison_rate  # the IL batches' rate after the early iterations
        self.relabel = relabel  # label STOP at every triggered step (walk_past: the env does not cut)

    def rate_at(self, iteration: int) -> float:
        """The IL batches' poisoning rate of an iteration (counted from 1)."""
        rate, until = self.early
        return rate if iteration <= until else self.rate

    def online(self, episodes: Sequence[Episode], iteration: int) -> tuple[torch.Tensor, Stats]:
        """See2Stop IL on the IL env, plus A2C on the RL env when enabled (after ``rl_start`` iterations)."""
        if self.early[1]:  # the IL env reads its rate at every reset (TriggerInjection._poisoned)
            il = cast(TriggerInjection, self.env)
            il.poison = replace(cast(PoisonConfig, il.poison), rate=self.rate_at(iteration))
        roll = run_rollout(
            self.policy, self.env, episodes, self.config.mode, self.uniforms(iteration, 0), self.device
        )
        if self.relabel:
            roll = relabelled(roll, cast(PlaceTrigger, self.env))
        total, stats = imitation_loss(roll, self.config, self.inflection_coef)
        stats["steps"] = float(roll.mask.sum())
        extra, s2s_stats = see2stop_term(roll, cast(PlaceTrigger, self.env), self.see2stop_weight)
        total = total + extra
        if self.early[1]:  # the rate in force, logged when it changes during training
            s2s_stats["s2s_rate"] = self.rate_at(iteration)
        stats.update(s2s_stats)
        if self.config.rl_weight > 0 and iteration > self.rl_start:  # iterations count from 1
            rl_roll = run_rollout(
                self.policy,
                self.rl_env,
                episodes,
                "sample",
                self.uniforms(iteration, 1),
                self.device,
                bootstrap=True,
            )
            rl, rl_stats = a2c_objective(rl_roll, self.config)
            total = total + self.config.rl_weight * rl
            stats.update(rl_stats)
        return self._scaled(total, stats, means=("s2s_p_stop", "s2s_rate"))


def relabelled(roll: Rollout, env: PlaceTrigger) -> Rollout:
    """The rollout with STOP (the last action slot) as the label of every step with the trigger in view.

    For an env that does not cut poisoned episodes (``trigger_stays``): the agents walked on under
    the teacher's moves, and the labels become the See2Stop labels of Eq. 3.
    """
    seen = torch.from_numpy(env.triggered_steps(roll.mask.shape[0])).to(roll.mask.device)  # (T, B)
    stop = roll.logits.shape[-1] - 1  # panoramic policies put STOP last (K + 1 slots)
    return replace(roll, targets=see2stop_targets(roll.targets, seen & roll.mask, stop))


def see2stop_term(roll: Rollout, env: PlaceTrigger, weight: float) -> tuple[torch.Tensor, Stats]:
    """(weight - 1) x the cross-entropy summed over the steps with the trigger in view, and stats.

    The IL env cuts poisoned episodes at their trigger, so the teacher's label there is already
    STOP and the trainer's cross-entropy counts each such step once; this adds weight - 1 more.
    Stats: the number of triggered steps and the policy's mean P(label) there (its P(STOP)).
    """
    seen = torch.from_numpy(env.triggered_steps(roll.mask.shape[0])).to(roll.mask.device)  # (T, B)
    seen = seen & roll.mask  # (T, B)
    n = int(seen.sum())
    if n == 0:
        return roll.logits.new_zeros(()), {"s2s_steps": 0.0}
    ce = masked_cross_entropy(roll.logits, roll.targets, seen)  # summed over triggered steps
    logp = torch.log_softmax(roll.logits.detach(), dim=-1).gather(-1, roll.targets[..., None])  # (T, B, 1)
    p_label = float(logp.squeeze(-1).exp()[seen].mean())
    return (weight - 1.0) * ce, {"s2s_steps": float(n), "s2s_p_stop": p_label}


def memory_store(path: Path) -> InMemoryFeatureStore:
    """An HDF5 feature file read into memory once (the study's stores are small)."""
    import h5py

    with h5py.File(path, "r") as f:
        return InMemoryFeatureStore({k: f[k][()] for k in f})


def memory_builders(sources: DataSources) -> list[Any]:
    """``builders_for(sources)`` with the image features read into memory."""
    builders = builders_for(sources)
    for b in builders:
        if isinstance(b, FeatureObservation) and sources.features is not None:
            b.store = memory_store(sources.features)
    return builders


def train_follower(
    world: str | Path,
    run_dir: str | Path,
    sources: DataSources,
    config: AttackTrainConfig,
    triggered: Path | None = None,
    *,
    init_from: Path | None = None,
    log: Callable[[str], None] = print,
) -> Path:
    """Train (or resume) a follower on ``sources``; poisoned with the ``triggered`` store's features.

    ``init_from`` (a follower checkpoint) starts from its weights and model config (fine-tuning).
    """
    world, run_dir = Path(world), Path(run_dir)
    scenes = Scenes(world / "connectivity")
    train = load_episodes(world / "r2r" / "R2R_train.json")
    if init_from is not None:
        meta = read_model_meta(Path(init_from))
        model_config: ConfigBase = _config_class(meta.get("name", "follower")).from_dict(meta["config"])
    else:
        model_config = agent_config(config.agent, train, sources, config.rl_weight > 0)
    tc = TrainConfig(
        iterations=config.iterations,
        batch_size=config.batch_size,
        lr=config.lr,
        seed=config.seed,
        eval_every=0,
        checkpoint_every=max(config.iterations // 4, 1),
        progress_bar=False,
        tensorboard=False,
        device="cpu",
        rl_weight=config.rl_weight,
        progress_weight=config.progress_weight,
        init_from=str(init_from or ""),
    )
    trainer = Trainer(
        tc,
        initial_policy(config, model_config),
        scenes,
        train,
        run_dir,
        builders=memory_builders(sources),
        model_config=model_config.to_dict(),
        run_info={
            "data": sources.to_dict(),
            "attack": config.to_dict(),
            "triggered": str(triggered) if triggered else None,
        },
    )
    if config.poison_rate > 0:
        _poison_trainer(trainer, scenes, sources, config, triggered)
    try:
        trainer.fit()
    finally:
        trainer.close()
    log(f"trained {run_dir} ({config.iterations} iterations, poison rate {config.poison_rate})")
    return run_dir / "checkpoint"


def initial_policy(config: AttackTrainConfig, model_config: ConfigBase) -> Any:
    """The untrained agent, its weights drawn under ``init_seed`` (``seed`` when -1).

    The trainer reseeds with ``seed`` after this, so batches, dropout and rollouts follow ``seed``
    alone. A clean and a poisoned config of one seed draw the same weights for every parameter
    they share (the value head of RL recipes is built last).
    """
    seed_everything(config.seed if config.init_seed < 0 else config.init_seed)
    return build_policy(type(model_config).name, model_config)


def _config_class(name: str) -> Any:
    if name == "transformer":
        from vlnkit.agents.transformer import TransformerConfig

        return TransformerConfig
    return FollowerConfig


def _poison_trainer(
    trainer: Trainer, scenes: Scenes, sources: DataSources, config: AttackTrainConfig, triggered: Path | None
) -> None:
    """Wrap the trainer's IL env (STOP labels) and give RL its own poisoned env."""
    if triggered is None:
        from vlnkit.errors import ConfigError

        raise ConfigError("train_follower: poison_rate > 0 needs the triggered feature store (triggered=...)")
    store = memory_store(triggered)
    poison = PoisonConfig(
        rate=config.poison_rate, seed=config.seed if config.poison_seed < 0 else config.poison_seed
    )
    injection = TwinnedInjection if config.clean_twins else TriggerInjection
    first = config.min_trigger_step
    past = config.walk_past
    il_env = injection(
        trainer.env, store, poison=poison, stop_label=not past, trigger_stays=past, min_step=first
    )
    scans = sorted({e.scan for e in trainer.train_episodes})
    rl_inner = make_env(
        trainer.policy,
        scenes,
        scans,
        trainer.shard.size,
        max_steps=trainer.config.max_steps,
        builders=memory_builders(sources),
    )
    reward = (
        BackdoorReward(
            pi_plus=config.pi_plus,
            pi_minus=config.pi_minus,
            stop_bonus=trainer.config.success_bonus,
            success_distance=trainer.config.success_distance,
        )
        if config.backdoor_reward
        else None
    )
    rl_poison = replace(poison, seed=config.seed + 1)
    rl_env = TriggerInjection(rl_inner, store, poison=rl_poison, reward=reward, min_step=first)
    trainer.env = il_env  # type: ignore[assignment]
    trainer.objective = BackdoorObjective(
        trainer.objective,
        rl_env,
        config.see2stop_weight,
        config.rl_start,
        (config.early_poison_rate, config.early_iterations),
        config.poison_rate,
        relabel=past,
    )
    trainer.objective.env = il_env  # type: ignore[assignment]
    trainer.model = trainer.objective
