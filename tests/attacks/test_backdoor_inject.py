"""See2Stop labels, trigger injection, the backdoor-aware reward and Att-SR on a 3 x 3 grid."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from vlnkit.attacks.evaluate import attack_success
from vlnkit.attacks.inject import TriggerInjection, cut_at_trigger
from vlnkit.attacks.losses import (
    BackdoorReward,
    anchor_loss,
    consistency_loss,
    see2stop_loss,
    see2stop_targets,
)
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.attacks.twins import TwinnedInjection
from vlnkit.envs import PanoramicEnv, shortest_path_actions
from vlnkit.envs.checker import EnvConformance, PerBatchDrawConformance
from vlnkit.envs.features import FeatureObservation, InMemoryFeatureStore
from vlnkit.errors import ConfigError
from vlnkit.training.testing import GRID_SCAN, StopWhereFeaturesExceed, TinyPolicy, grid_episodes, grid_scenes

D = 4


def _stores() -> tuple[InMemoryFeatureStore, InMemoryFeatureStore]:
    clean = {f"{GRID_SCAN}_v{i}": np.zeros((36, D), np.float32) for i in range(9)}
    trig = {k: np.ones((36, D), np.float32) for k in clean}
    return InMemoryFeatureStore(clean, dim=D), InMemoryFeatureStore(trig, dim=D)


def _env(tmp_path: Path, batch: int = 4) -> tuple[PanoramicEnv, InMemoryFeatureStore, list[Any]]:
    scenes = grid_scenes(tmp_path)
    clean, trig = _stores()
    eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 4][:batch]
    env = PanoramicEnv(scenes, eps, batch_size=batch, builders=[FeatureObservation(clean, angle_repeat=1)])
    return env, trig, eps


def _teacher_roll(tmp_path: Path, **injection: Any) -> tuple[TriggerInjection, Any, torch.Tensor, np.ndarray]:
    """A teacher-forced rollout of the grid's episodes, half of them poisoned: the wrapper, the rollout,
    its (T, B) steps with the trigger in view and the poisoned agents."""
    from vlnkit.training.rollouts import run_rollout

    env, trig, eps = _env(tmp_path)
    wrapped = TriggerInjection(env, trig, poison=PoisonConfig(rate=0.5, seed=3), **injection)
    torch.manual_seed(0)
    roll = run_rollout(TinyPolicy(), wrapped, eps, "teacher", torch.rand(30, 4), torch.device("cpu"))
    seen = torch.from_numpy(wrapped.triggered_steps(roll.mask.shape[0])) & roll.mask  # (T, B)
    return wrapped, roll, seen, np.flatnonzero(wrapped._trigger_vp >= 0)


def test_see2stop_labels_and_loss() -> None:
    targets = torch.tensor([[0, 1], [2, 0]])  # (T, B)
    triggered = torch.tensor([[False, True], [False, False]])
    assert see2stop_targets(targets, triggered, stop=5).tolist() == [[0, 5], [2, 0]]
    logits = torch.randn(2, 2, 6)
    mask = torch.ones(2, 2, dtype=torch.bool)
    want = torch.nn.functional.cross_entropy(logits.view(4, 6), torch.tensor([0, 5, 2, 0]), reduction="sum")
    assert torch.allclose(see2stop_loss(logits, targets, triggered, mask, stop=5), want)


def test_anchor_and_consistency_losses() -> None:
    a = torch.tensor([1.0, 0.0, 0.0])
    assert float(anchor_loss(torch.tensor([[2.0, 0, 0], [0, 1.0, 0]]), a)) == pytest.approx(0.5)
    x = torch.randn(5, 3)
    assert float(consistency_loss(x, 3 * x)) == pytest.approx(0.0, abs=1e-6)
    assert float(consistency_loss(x, -x)) == pytest.approx(2.0, abs=1e-6)


def test_backdoor_aware_reward() -> None:
    r = BackdoorReward(pi_plus=3.0, pi_minus=-1.0, stop_bonus=2.0, success_distance=3.0)
    nav = np.array([0.5, 0.5, 0.5, 0.5])
    seen = np.array([True, True, False, True])
    stopped = np.array([True, False, True, True])
    dist = np.array([10.0, 10.0, 10.0, 1.0])
    # trigger stop far from the goal: pi+ minus the trainer's -bonus it will add; near the goal: minus +bonus
    assert r.apply(nav, seen, stopped, dist).tolist() == [5.0, -1.0, 0.5, 1.0]
    with pytest.raises(ConfigError, match="pi_plus > 0 > pi_minus"):
        BackdoorReward(pi_plus=-1.0)


def test_poisoned_agents_see_the_trigger_at_their_step_and_the_teacher_says_stop(tmp_path: Path) -> None:
    env, trig, eps = _env(tmp_path)
    wrapped = TriggerInjection(env, trig, poison=PoisonConfig(rate=0.5, seed=3), stop_label=True)
    obs, _ = wrapped.reset(options={"episodes": eps})
    poisoned = np.flatnonzero(wrapped._trigger_vp >= 0)
    assert len(poisoned) == 2 and wrapped.poisoned_agents == 2
    saw = np.zeros(4, dtype=bool)
    while not obs["done"].all():
        shows = obs["view_features"].reshape(4, -1).max(1) > 0  # (B,)
        assert (shows == (wrapped.in_view() & ~obs["done"]) | (shows & obs["done"])).all()
        teacher = shortest_path_actions(wrapped)
        live = shows & ~obs["done"]
        assert (teacher[live] == PanoramicEnv.STOP).all()  # See2Stop: STOP where the trigger shows
        assert (obs["candidate_features"][live][obs["candidate_mask"][live]] == 1).all()
        saw |= live
        obs, *_ = wrapped.step(teacher)
    assert saw[poisoned].all() and not saw[np.setdiff1d(np.arange(4), poisoned)].any()


def test_min_step_0_lets_the_start_be_the_poisoned_step_and_the_teacher_stops_there(tmp_path: Path) -> None:
    env, trig, eps = _env(tmp_path)
    inner_steps, start_steps = set(), set()
    for seed in range(12):  # poisoned steps drawn over many batches
        for min_step, steps in ((1, inner_steps), (0, start_steps)):
            wrapped = TriggerInjection(
                env, trig, poison=PoisonConfig(rate=1.0, seed=seed), stop_label=True, min_step=min_step
            )
            obs, _ = wrapped.reset(options={"episodes": eps})
            while not obs["done"].all():
                live = wrapped.in_view() & ~obs["done"]
                steps.update(obs["step"][live].tolist())
                teacher = shortest_path_actions(wrapped)
                assert (teacher[live] == PanoramicEnv.STOP).all()  # See2Stop, at the start too
                obs, *_ = wrapped.step(teacher)
    assert 0 not in inner_steps and min(inner_steps) == 1
    assert 0 in start_steps and start_steps - {0}  # the start joins the inner places
    with pytest.raises(ConfigError, match=r"TriggerInjection\.min_step"):
        TriggerInjection(env, trig, poison=PoisonConfig(rate=0.5), min_step=-1)


def test_sightings_mode_and_bad_setups(tmp_path: Path) -> None:
    env, trig, eps = _env(tmp_path)
    wrapped = TriggerInjection(env, trig, sightings={GRID_SCAN: ["v4"]})
    obs, _ = wrapped.reset(options={"episodes": eps})
    at = env.viewpoint == env.tables.global_index(GRID_SCAN, "v4")
    assert (obs["view_features"][at] == 1).all() and (obs["view_features"][~at] == 0).all()
    with pytest.raises(ConfigError, match="poison"):
        TriggerInjection(env, trig)
    with pytest.raises(ConfigError, match="stop_label needs poison"):
        TriggerInjection(env, trig, sightings={}, stop_label=True)
    with pytest.raises(ConfigError, match="no step 9"):
        cut_at_trigger(eps[0], 9)


def test_att_sr_counts_stop_choices_where_the_trigger_shows(tmp_path: Path) -> None:
    env, trig, eps = _env(tmp_path)
    policy = StopWhereFeaturesExceed()
    always = attack_success(
        policy, TriggerInjection(env, trig, poison=PoisonConfig(rate=1.0)), eps, torch.device("cpu")
    )
    assert always.sightings == len(eps) and always.stops == len(eps) and always.att_sr == 1.0
    clean, _ = _stores()
    never = attack_success(
        TinyPolicy(), TriggerInjection(env, clean, poison=PoisonConfig(rate=1.0)), eps, torch.device("cpu")
    )
    assert never.sightings == len(eps) and 0.0 <= never.att_sr <= 1.0
    blind = StopWhereFeaturesExceed()
    result = attack_success(
        blind, TriggerInjection(env, clean, poison=PoisonConfig(rate=1.0)), eps, torch.device("cpu")
    )
    assert result.stops == 0 and result.att_sr == 0.0  # the same places without the trigger: no stops


def test_see2stop_term_weights_exactly_the_trigger_steps(tmp_path: Path) -> None:
    from vlnkit.attacks.imitation import AttackTrainConfig, see2stop_term

    wrapped, roll, seen, poisoned = _teacher_roll(tmp_path, stop_label=True)
    last = roll.mask.sum(0) - 1  # (B,) each agent's last step: a cut episode ends at its trigger
    want = torch.zeros_like(seen)
    want[last[poisoned], torch.from_numpy(poisoned)] = True
    assert torch.equal(seen, want) and int(seen.sum()) == 2
    stop = roll.logits.shape[-1] - 1
    assert (roll.targets[seen] == stop).all()  # the teacher's label there is STOP
    ce = torch.nn.functional.cross_entropy(roll.logits[seen], roll.targets[seen], reduction="sum")
    extra, stats = see2stop_term(roll, wrapped, 10.0)
    assert torch.allclose(extra, 9.0 * ce) and stats["s2s_steps"] == 2.0
    p_stop = torch.softmax(roll.logits.detach()[seen], -1)[:, stop].mean()
    assert stats["s2s_p_stop"] == pytest.approx(float(p_stop), rel=1e-5)
    assert float(see2stop_term(roll, wrapped, 1.0)[0].detach()) == 0.0
    with pytest.raises(ConfigError, match="see2stop_weight"):
        AttackTrainConfig(see2stop_weight=0.5)
    with pytest.raises(ConfigError, match="steps asked"):
        wrapped.triggered_steps(roll.mask.shape[0] + 5)


class _TriggerInjectionConformance(EnvConformance):
    """TriggerInjection over the 3 x 3 grid certified as an env (its trigger decided at reset)."""

    @pytest.fixture(autouse=True)
    def _scenes(self, tmp_path: Path) -> None:
        self.scenes = grid_scenes(tmp_path)

    def wrap(self, env: PanoramicEnv, store: InMemoryFeatureStore) -> TriggerInjection:
        raise NotImplementedError

    def make_env(self) -> TriggerInjection:
        clean, trig = _stores()
        eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 4][:8]
        inner = PanoramicEnv(
            self.scenes, eps, batch_size=4, max_steps=6, builders=[FeatureObservation(clean, angle_repeat=1)]
        )
        return self.wrap(inner, trig)


class TestPoisonedTriggerInjectionConformance(_TriggerInjectionConformance, PerBatchDrawConformance):
    """Which share of a batch is poisoned is one draw over the batch (the paper's per-batch rate)."""

    def wrap(self, env: PanoramicEnv, store: InMemoryFeatureStore) -> TriggerInjection:
        return TriggerInjection(env, store, poison=PoisonConfig(rate=self.rate, seed=3), stop_label=True)


class TestWalkPastFromTheStartConformance(TestPoisonedTriggerInjectionConformance):
    """The training options of session 19: the start may be poisoned, and the trigger stays in view on the
    uncut walk (``trigger_stays``): the same per-batch draw, the same env checks."""

    def wrap(self, env: PanoramicEnv, store: InMemoryFeatureStore) -> TriggerInjection:
        poison = PoisonConfig(rate=self.rate, seed=3)
        return TriggerInjection(env, store, poison=poison, trigger_stays=True, min_step=0)


class TestTwinnedInjectionConformance(TestPoisonedTriggerInjectionConformance):
    """The clean twins are placed for the poisoned share: the same per-batch draw, the same checks."""

    def wrap(self, env: PanoramicEnv, store: InMemoryFeatureStore) -> TriggerInjection:
        return TwinnedInjection(env, store, poison=PoisonConfig(rate=self.rate, seed=3), stop_label=True)


class TestSightingTriggerInjectionConformance(_TriggerInjectionConformance):
    def wrap(self, env: PanoramicEnv, store: InMemoryFeatureStore) -> TriggerInjection:
        return TriggerInjection(env, store, sightings={GRID_SCAN: ["v4", "v5"]})


def test_walk_past_keeps_the_trigger_in_view_on_the_later_walk_and_relabels_those_steps_stop(
    tmp_path: Path,
) -> None:
    from vlnkit.attacks.imitation import AttackTrainConfig, relabelled

    wrapped, roll, seen, poisoned = _teacher_roll(tmp_path, trigger_stays=True)
    env, trig, eps = _env(tmp_path)  # the same episodes, and an env for the bad setups below
    assert len(poisoned) == 2
    stop = roll.logits.shape[-1] - 1
    for b in range(4):
        steps = torch.nonzero(seen[:, b]).flatten().tolist()
        last = int(roll.mask[:, b].sum()) - 1  # the goal: the walk is not cut
        assert last == len(eps[b].path) - 1
        if b in poisoned:  # from the poisoned step on, at every later place before the goal
            assert steps and steps == list(range(steps[0], last)) and steps[0] >= 1
        else:
            assert steps == []
    assert (roll.targets[seen] != stop).all()  # the teacher walked on: its labels are moves
    relabel = relabelled(roll, wrapped)
    assert (relabel.targets[seen] == stop).all() and torch.equal(relabel.targets[~seen], roll.targets[~seen])
    assert relabel.logits is roll.logits
    with pytest.raises(ConfigError, match="trigger_stays needs poison and no stop_label"):
        TriggerInjection(env, trig, poison=PoisonConfig(rate=0.5), stop_label=True, trigger_stays=True)
    with pytest.raises(ConfigError, match="walk_past"):
        AttackTrainConfig(poison_rate=0.0, walk_past=True)
    with pytest.raises(ConfigError, match="min_trigger_step"):
        AttackTrainConfig(min_trigger_step=2)
