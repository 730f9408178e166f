"""INTUIT-VLNCE: the Geist's look-ahead targets, intuition weights and losses, oracles, bad input."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from vlnkit.agents.cma import CMAConfig
from vlnkit.datasets import read_r2r_ce
from vlnkit.envs.continuous import ContinuousEnv, episode_floors
from vlnkit.envs.oracles import LAW_REACH, NO_TARGET, STOP, ContinuousOracle, geist_targets, oracle_waypoints
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.procedural.coords import habitat_to_matterport
from vlnkit.scenes.procedural.worldmaps import WorldMaps
from vlnkit.training.continuous import (
    ContinuousRollout,
    ContinuousTrainConfig,
    continuous_loss,
    intuition_loss,
    intuition_weights,
)
from vlnkit.training.continuous_runs import episode_maps


class CountingBuilder:
    """An observation builder that only counts how often the env asks it for an observation."""

    def __init__(self) -> None:
        self.calls = 0

    def spec(self, targets):
        return {}

    def build(self, state):
        self.calls += 1
        return {}


@pytest.fixture(scope="module")
def episodes(small_ce_world: Path) -> list:
    return read_r2r_ce(small_ce_world / "r2r_ce" / "train" / "train.json.gz")


@pytest.fixture(scope="module")
def floors(small_ce_world: Path, episodes: list) -> dict:
    maps = WorldMaps(small_ce_world)
    return {k: maps[k] for k in episode_floors(episodes)}


@pytest.mark.parametrize("kind", ["shortest", "law"])
def test_geist_targets_walk_the_oracle_path_without_moving_the_agent_or_rendering(
    kind, episodes, floors
) -> None:
    builder = CountingBuilder()
    env = ContinuousEnv(floors, episodes, batch_size=3, max_steps=300, builders=[builder])
    eps = episodes[:3]
    obs, _ = env.reset(options={"episodes": eps})
    oracle = ContinuousOracle(kind, env.backend, env.keys)
    progress = oracle.start(eps)
    for _ in range(6):  # a recorded pose a few oracle steps in
        a, _ = oracle.actions(obs["scan"], obs["position"][:, :2], obs["heading"], progress, ~obs["done"])
        obs, *_ = env.step(a)
        progress = oracle.advance(obs["position"][:, :2], progress)
    pose = (obs["position"].copy(), obs["heading"].copy(), obs["step"].copy())
    calls = builder.calls
    steps = 12
    targets = geist_targets(env, oracle, obs, progress, steps)  # (B, I)
    assert targets.shape == (3, steps)
    now = env.observe()
    assert builder.calls == calls  # nothing rendered (no observation built)
    np.testing.assert_array_equal(now["position"], pose[0])  # the real agent did not move
    np.testing.assert_array_equal(now["heading"], pose[1])
    np.testing.assert_array_equal(now["step"], pose[2])
    # the real agent, executing the oracle step by step from here, takes exactly the I targets
    for i in range(steps):
        a, _ = oracle.actions(obs["scan"], obs["position"][:, :2], obs["heading"], progress, ~obs["done"])
        live = targets[:, i] != NO_TARGET
        np.testing.assert_array_equal(a[live], targets[live, i])
        assert np.all(obs["done"][~live] | (targets[~live, max(i - 1, 0)] == STOP) | (i == 0))
        obs, *_ = env.step(np.where(live, targets[:, i], STOP))
        progress = oracle.advance(obs["position"][:, :2], progress)


def test_law_waypoints_lead_through_the_reference_path(episodes, floors) -> None:
    ep = next(e for e in episodes if len(e.continuous.reference_path) >= 3)
    pts = oracle_waypoints("law", ep)
    assert len(pts) == len(ep.continuous.reference_path) - 1
    np.testing.assert_allclose(pts[-1], habitat_to_matterport(ep.continuous.goal_position)[:2])
    assert len(oracle_waypoints("shortest", ep)) == 1
    env = ContinuousEnv(floors, [ep], batch_size=1, max_steps=400)
    obs, _ = env.reset(options={"episodes": [ep]})
    oracle = ContinuousOracle("law", env.backend, env.keys)
    progress, closest = oracle.start([ep]), np.full(len(pts), np.inf)
    while not obs["done"].all():
        closest = np.minimum(closest, np.hypot(*(pts - obs["position"][0, :2]).T))
        a, _ = oracle.actions(obs["scan"], obs["position"][:, :2], obs["heading"], progress, ~obs["done"])
        obs, *_ = env.step(a)
        progress = oracle.advance(obs["position"][:, :2], progress)
    reached = closest < LAW_REACH + 0.3  # every waypoint passed near (skipped ones aside)
    assert reached.mean() >= 0.5 and progress[0] == len(pts) - 1


def test_intuition_weights_uniform_and_decaying() -> None:
    u = intuition_weights(15, "uniform", 0.5)
    torch.testing.assert_close(u, torch.full((15,), 1 / 15))
    d = intuition_weights(5, "decay", 0.5)
    assert torch.isclose(d.sum(), torch.tensor(1.0)) and torch.all(d[1:] < d[:-1])
    torch.testing.assert_close(d[1:] / d[:-1], torch.full((4,), 0.5))
    with pytest.raises(ConfigError, match="I >= 1"):
        intuition_weights(0, "uniform", 0.5)


def test_intuition_loss_is_inflection_weighted_ce_and_skips_missing_targets() -> None:
    torch.manual_seed(0)
    logits = torch.randn(4, 2, 3, 4)  # (T, B, I, 4)
    targets = torch.tensor(
        [
            [[1, 1, 2]] * 2,
            [[1, 2, NO_TARGET]] * 2,
            [[2, NO_TARGET, NO_TARGET]] * 2,
            [[0, NO_TARGET, NO_TARGET]] * 2,
        ]
    )  # (T, B, I)
    mask = torch.ones(4, 2, dtype=torch.bool)
    m = torch.tensor([1.0, 0.0, 0.0])  # only the current action counts
    got = intuition_loss(logits, targets, mask, m, omega=1.0)
    ce = torch.nn.functional.cross_entropy(
        logits[:, :, 0].flatten(0, 1), targets[..., 0].flatten(), reduction="sum"
    )
    torch.testing.assert_close(got, ce / 4)  # each episode's steps weighted 1/T
    # NO_TARGET entries contribute nothing: changing their logits leaves the loss unchanged
    other = logits.clone()
    other[1:, :, 2] += 5.0
    m3 = torch.full((3,), 1 / 3)
    torch.testing.assert_close(
        intuition_loss(logits, targets, mask, m3, 3.2), intuition_loss(other, targets, mask, m3, 3.2)
    )


def test_loss_stats_report_head_zero_comparably_across_intuition_steps() -> None:
    torch.manual_seed(1)
    logits = torch.randn(3, 2, 4, 4, requires_grad=True)  # (T, B, I, 4)
    targets = torch.randint(0, 4, (3, 2, 4))  # (T, B, I)
    mask = torch.ones(3, 2, dtype=torch.bool)
    roll = ContinuousRollout(logits, targets, mask, torch.ones(4, 2), progress=None)
    config = ContinuousTrainConfig(intuition_weighting="decay", intuition_decay=0.5, progress_weight=0.0)
    loss, stats = continuous_loss(roll, config, omega=1.0)
    m = intuition_weights(4, "decay", 0.5)
    torch.testing.assert_close(loss, intuition_loss(logits, targets, mask, m, 1.0) / 2)
    head0 = intuition_loss(logits, targets, mask, torch.tensor([1.0, 0, 0, 0]), 1.0) / 2
    assert stats["action_now"] == pytest.approx(float(head0.detach()))
    assert stats["action_now"] != pytest.approx(stats["action"])  # I > 1: not the weighted mean
    one = ContinuousRollout(logits[:, :, :1], targets[:, :, :1], mask, torch.ones(4, 2), progress=None)
    _, stats1 = continuous_loss(one, config, omega=1.0)
    assert stats1["action_now"] == pytest.approx(stats1["action"]) == pytest.approx(float(head0.detach()))


def test_bad_input_is_refused_before_training(small_ce_world: Path, episodes) -> None:
    with pytest.raises(ConfigError, match="intuition_steps"):
        CMAConfig(intuition_steps=0)
    for p in (0.0, 1.5, -0.1):
        with pytest.raises(ConfigError, match="dagger_p"):
            ContinuousTrainConfig(dagger_p=p)
    ContinuousTrainConfig(dagger_p=1.0)  # P = 1 is allowed (beta stays 1)
    maps = WorldMaps(small_ce_world)
    ep = episodes[0]
    info = ep.continuous
    wall = dataclasses.replace(ep, continuous=dataclasses.replace(info, start_position=(-50.0, 0.0, 50.0)))
    with pytest.raises(DataFormatError, match="inside a wall") as err:
        episode_maps([wall], maps, "train.json.gz")
    assert ep.instr_id in str(err.value) and "start_position" in str(err.value)
    ghost = dataclasses.replace(ep, scan="no_such_scan")
    with pytest.raises(DataFormatError, match="no occupancy map") as err:
        episode_maps([ghost], maps, "train.json.gz")
    assert "scene_id" in str(err.value)


class OpenFloors:
    """A user's backend (as habitat-sim's PathFinder would be): open floors, straight geodesics, a
    turn-then-walk follower; plus a fake RGB-D builder. Nothing procedural: the seam alone."""

    def __init__(self, heights: dict[tuple[str, int], float]) -> None:
        self.heights = heights  # (scan, floor) -> height of that floor (the episodes' start heights)

    def floors(self) -> list[tuple[str, int]]:
        return sorted(self.heights)

    def floor_height(self, floor: tuple[str, int]) -> float:
        return self.heights[floor]

    def navigable(self, floor, xy):  # type: ignore[no-untyped-def]
        return np.ones(len(xy), dtype=bool)

    def move(self, floor, xy, heading, distance):  # type: ignore[no-untyped-def]
        return xy + distance * np.column_stack([np.sin(heading), np.cos(heading)]), np.zeros(len(xy), bool)

    def geodesic_distance(self, floor, xy, goals):  # type: ignore[no-untyped-def]
        return np.hypot(*(goals - xy).T)

    def random_point(self, floor, rng):  # type: ignore[no-untyped-def]
        return 0.0, 0.0

    def follower_actions(self, floor, xy, heading, goals):  # type: ignore[no-untyped-def]
        d = goals - xy  # (N, 2)
        off = (np.arctan2(d[:, 0], d[:, 1]) - heading + np.pi) % (2 * np.pi) - np.pi  # (N,)
        turn = np.where(off > 0, 3, 2)  # right is clockwise
        return np.where(np.hypot(*d.T) < 0.25, 0, np.where(np.abs(off) < np.radians(10), 1, turn))


class FakeViews:
    """Constant RGB-D feature grids with the egocentric builder's keys and shapes."""

    def spec(self, targets):  # type: ignore[no-untyped-def]
        from vlnkit.envs.core import ArraySpec

        return {
            "rgb_features": ArraySpec("float32", (1280, 9)),
            "depth_features": ArraySpec("float32", (32, 9)),
        }

    def build(self, state):  # type: ignore[no-untyped-def]
        b = len(state.scan)
        return {
            "rgb_features": np.ones((b, 1280, 9), np.float32),
            "depth_features": np.ones((b, 32, 9), np.float32),
        }


def test_the_trainer_runs_real_r2r_ce_episodes_on_a_user_backend(data_root: Path, tmp_path: Path) -> None:
    from vlnkit.agents import registry
    from vlnkit.agents.policy import GreedyPolicyAgent
    from vlnkit.agents.text import Vocabulary
    from vlnkit.training.continuous_eval import rollout_continuous
    from vlnkit.training.continuous_runs import read_ce_episodes
    from vlnkit.training.continuous_trainer import ContinuousTrainer

    eps = read_ce_episodes(data_root / "r2r_ce/R2R_VLNCE_v1-3_preprocessed/val_seen/val_seen.json.gz")[:4]
    heights = {(e.scan, k): habitat_to_matterport(e.continuous.start_position)[2] for k, e in enumerate(eps)}
    env = ContinuousEnv(OpenFloors(heights), eps, batch_size=2, max_steps=60, builders=[FakeViews()])
    words = Vocabulary.build([e.instruction for e in eps], min_count=1).words[4:]
    text = dataclasses.replace(CMAConfig().text, vocabulary=tuple(words), glove_init=False)
    policy = registry.make_policy("cma", CMAConfig(intuition_steps=3, hidden_size=32, text=text))
    config = ContinuousTrainConfig(
        iterations=2,
        batch_size=2,
        oracle="law",
        mode="dagger",
        dagger_rounds=2,
        dagger_episodes=2,
        max_steps=60,
        progress_bar=False,
    )
    trainer = ContinuousTrainer(config, policy, env, eps, tmp_path / "run")  # type: ignore[arg-type]
    stats = trainer.fit()
    trainer.close()
    assert np.isfinite(stats["loss"]) and trainer.info["omega"] >= 1.0
    sub, _ = rollout_continuous(GreedyPolicyAgent(policy, torch.device("cpu")), env, eps)  # type: ignore[arg-type]
    assert sorted(sub) == sorted(e.instr_id for e in eps)


def test_sr_stop_counts_only_agents_that_called_stop(small_ce_world: Path) -> None:
    # The scorer's sr also counts an agent cut off at the step limit inside the goal radius;
    # sr_stop is habitat's Success rule (STOP called there), the one VLN-CE reports.
    from vlnkit.envs.continuous import matterport_to_habitat
    from vlnkit.training.continuous_eval import score_rollouts

    path = small_ce_world / "r2r_ce" / "val_unseen" / "val_unseen.json.gz"
    eps = read_r2r_ce(path, gt_path=path.with_name("val_unseen_gt.json.gz"))[:2]
    env = ContinuousEnv(episode_maps(eps, WorldMaps(small_ce_world), path), eps, batch_size=2)
    sub = {}
    for ep, stop in zip(eps, (True, False), strict=True):
        points = [matterport_to_habitat(habitat_to_matterport(p)) for p in ep.continuous.gt_locations]
        sub[ep.instr_id] = [
            {"position": list(p), "heading": 0.0, "stop": stop and k == len(points) - 1}
            for k, p in enumerate(points)
        ]
    summary = score_rollouts(sub, {}, eps, env)
    assert summary["sr"] == 1.0 and summary["stopped"] == 0.5 and summary["sr_stop"] == 0.5


def test_validation_selects_the_best_spl_checkpoint_on_a_spread_subset(
    small_ce_world: Path, episodes: list, floors: dict, tmp_path: Path
) -> None:
    import json

    from vlnkit.agents import registry
    from vlnkit.agents.text import Vocabulary
    from vlnkit.training.continuous_trainer import ContinuousTrainer, spread

    eps = episodes[:6]
    assert spread(eps, 3) == [eps[0], eps[2], eps[4]] and spread(eps, 0) == eps and spread(eps, 9) == eps
    env = ContinuousEnv(floors, eps, batch_size=2, max_steps=30, builders=[FakeViews()])
    words = Vocabulary.build([e.instruction for e in eps], min_count=1).words[4:]
    text = dataclasses.replace(CMAConfig().text, vocabulary=tuple(words), glove_init=False)
    policy = registry.make_policy("cma", CMAConfig(hidden_size=32, text=text))
    config = ContinuousTrainConfig(
        iterations=4, batch_size=2, max_steps=30, eval_every=1, eval_episodes=3, progress_bar=False
    )
    trainer = ContinuousTrainer(  # type: ignore[arg-type]
        config, policy, env, eps[:4], tmp_path / "run", val_env=env, val_episodes=eps
    )
    assert trainer.val_episodes == [eps[0], eps[2], eps[4]]
    trainer.fit()
    trainer.close()
    logged = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    spl = [r["val_spl"] for r in logged]
    assert len(spl) == 4
    best = 1 + spl.index(max(spl))  # the first of equal SPLs, not the latest
    assert trainer.best == {"metric": "spl", "value": max(spl), "iteration": best}
    assert (tmp_path / "run" / "checkpoint").resolve().name == f"ckpt_{best:06d}"


@pytest.fixture
def cma_trainer(episodes: list, floors: dict, tmp_path: Path) -> Callable[..., Any]:
    """CMA trainers on 4 episodes of the small world (fake views), one run folder per name."""
    from vlnkit.agents import registry
    from vlnkit.agents.text import Vocabulary
    from vlnkit.training.continuous_trainer import ContinuousTrainer

    eps = episodes[:4]
    env = ContinuousEnv(floors, eps, batch_size=2, max_steps=30, builders=[FakeViews()])
    words = Vocabulary.build([e.instruction for e in eps], min_count=1).words[4:]
    text = dataclasses.replace(CMAConfig().text, vocabulary=tuple(words), glove_init=False)

    def trainer(
        run: str, hidden: int = 32, model: dict[str, Any] | None = None, train: list | None = None, **kw: Any
    ) -> ContinuousTrainer:
        torch.manual_seed(0)  # the same initial weights for every trainer of one model config
        config_cls = registry.agent_spec(str((model or {}).get("agent", "cma"))).config
        fields = {k: v for k, v in (model or {}).items() if k != "agent"}
        policy = registry.make_policy(config_cls.name, config_cls(hidden_size=hidden, text=text, **fields))
        config = ContinuousTrainConfig(batch_size=2, max_steps=30, progress_bar=False, **kw)
        return ContinuousTrainer(config, policy, env, train or eps, tmp_path / run)  # type: ignore[arg-type]

    return trainer


def test_a_fresh_run_starts_from_another_runs_weights_and_refuses_another_model(
    cma_trainer: Callable[..., Any], tmp_path: Path
) -> None:
    first = cma_trainer("tf", iterations=2)
    first.fit()
    first.close()
    trained = {k: v.clone() for k, v in first.module.state_dict().items()}
    tuned = cma_trainer(
        "dagger",
        iterations=3,
        mode="dagger",
        dagger_rounds=3,
        dagger_episodes=2,
        seed=1,
        init_from=str(tmp_path / "tf" / "checkpoint"),
    )
    start = tuned.module.state_dict()
    assert all(torch.equal(start[k], v) for k, v in trained.items())  # the TF run's weights, not fresh ones
    assert tuned.info["init_from"]["iteration"] == 2
    assert tuned.optimizer.state == {}  # a fresh optimizer
    tuned.fit()
    tuned.close()
    assert any(not torch.equal(tuned.module.state_dict()[k], v) for k, v in trained.items())
    with pytest.raises(ConfigError, match="model config differs"):
        cma_trainer("other", hidden=16, init_from=str(tmp_path / "tf" / "checkpoint"))
    stored = json.loads((tmp_path / "tf" / "config.json").read_text())
    del stored["train"]["init_from"]  # a run written before the field existed still resumes
    (tmp_path / "tf" / "config.json").write_text(json.dumps(stored))
    assert cma_trainer("tf", iterations=3).iteration == 2


@pytest.mark.parametrize("agent", ["cma", "seq2seq_ce"])
@pytest.mark.parametrize("mode", ["teacher", "dagger"])
def test_no_instruction_ablation_trains_the_same_weights_whatever_the_instructions(
    cma_trainer: Callable[..., Any], episodes: list, agent: str, mode: str
) -> None:
    """Trained on the same episodes with every instruction rewritten (same length, other words), a
    no-instruction run ends with bit-identical weights and losses: no instruction reaches the model in
    training or in the DAgger aggregate. With the instruction (the default) they differ."""
    eps = episodes[:4]
    rewritten = [
        dataclasses.replace(e, instruction=" ".join(["stop"] * len(e.instruction.split()))) for e in eps
    ]
    kw = {"iterations": 2, "mode": mode, "dagger_rounds": 2, "dagger_episodes": 2}
    for ablation in ("none", "unk"):
        runs = []
        for name, train in (("real", eps), ("rewritten", rewritten)):
            model = {"agent": agent, "instruction_ablation": ablation}
            trainer = cma_trainer(f"{agent}_{mode}_{ablation}_{name}", model=model, train=train, **kw)
            trainer.fit()
            trainer.close()
            runs.append(trainer)
        weights = [r.module.state_dict() for r in runs]
        same = all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
        assert same == (ablation == "unk"), ablation


def test_init_optimizer_carries_the_checkpoints_adam_state_with_this_runs_lr(
    cma_trainer: Callable[..., Any], tmp_path: Path
) -> None:
    first = cma_trainer("tf", iterations=2, lr=1e-3)
    first.fit()
    first.close()
    adam = first.optimizer.state_dict()
    source = str(tmp_path / "tf" / "checkpoint")
    fresh = cma_trainer("fresh", iterations=3, init_from=source, lr=5e-4)
    assert fresh.optimizer.state == {}  # the default: a fresh Adam, as every earlier row
    carried = cma_trainer("carried", iterations=3, init_from=source, init_optimizer=True, lr=5e-4)
    state = carried.optimizer.state_dict()
    assert state["state"].keys() == adam["state"].keys() and len(adam["state"]) > 0
    for k, moments in adam["state"].items():
        assert float(state["state"][k]["step"]) == 2.0  # the TF run's two updates
        assert torch.equal(state["state"][k]["exp_avg"], moments["exp_avg"])
        assert torch.equal(state["state"][k]["exp_avg_sq"], moments["exp_avg_sq"])
    assert all(g["lr"] == 5e-4 for g in carried.optimizer.param_groups)  # this run's lr, not the stored one
    assert carried.info["init_from"]["optimizer"] == "carried over"
    carried.fit()
    carried.close()
    stored = json.loads((tmp_path / "carried" / "config.json").read_text())
    assert stored["train"]["init_optimizer"] is True
    with pytest.raises(ConfigError, match="init_optimizer"):
        ContinuousTrainConfig(init_optimizer=True)  # nothing to carry it from


class AlwaysStop:
    """A policy wrapper whose every step's argmax is STOP (the wrapped policy's state is kept)."""

    def __init__(self, policy) -> None:  # type: ignore[no-untyped-def]
        self.policy = policy

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(self.policy, name)

    def step(self, batch, state):  # type: ignore[no-untyped-def]
        out = self.policy.step(batch, state)
        logits = torch.full_like(out.logits, -5.0)
        logits[:, STOP] = 5.0
        return dataclasses.replace(out, logits=logits)


def test_dagger_relabels_a_policy_stop_inside_the_radius_as_stop(
    small_ce_world: Path, episodes: list, floors: dict
) -> None:
    # Session 8's measured fault: the oracle says STOP only at the goal, so a policy STOP 0.25-3 m from
    # it (a success by the scorer) was recorded as "keep walking". With relabel_stop it is STOP.
    from vlnkit.agents import registry
    from vlnkit.agents.text import Vocabulary
    from vlnkit.scenes.procedural.coords import matterport_to_habitat
    from vlnkit.training.continuous import relabel_stops, run_continuous_rollout
    from vlnkit.training.continuous_trainer import _split, round_stats

    ep, far = episodes[0], episodes[1]
    env = ContinuousEnv(floors, [ep], batch_size=1, max_steps=300, builders=[FakeViews()])
    obs, info = env.reset(options={"episodes": [ep]})
    oracle = ContinuousOracle("law", env.backend, env.keys)
    progress = oracle.start([ep])
    while not 1.0 < info["distance"][0] < 2.5:  # walk the oracle to 1-2.5 m (geodesic) from the goal
        a, _ = oracle.actions(obs["scan"], obs["position"][:, :2], obs["heading"], progress, ~obs["done"])
        assert not obs["done"][0]
        obs, _, _, _, info = env.step(a)
        progress = oracle.advance(obs["position"][:, :2], progress)
    start = matterport_to_habitat(obs["position"][0])
    near = dataclasses.replace(ep, continuous=dataclasses.replace(ep.continuous, start_position=start))
    env = ContinuousEnv(floors, [near, far], batch_size=2, max_steps=30, builders=[FakeViews()])
    words = Vocabulary.build([e.instruction for e in episodes], min_count=1).words[4:]
    text = dataclasses.replace(CMAConfig().text, vocabulary=tuple(words), glove_init=False)
    policy = AlwaysStop(registry.make_policy("cma", CMAConfig(hidden_size=32, text=text)))

    def roll(radius: float):  # type: ignore[no-untyped-def]
        with torch.no_grad():
            return run_continuous_rollout(
                policy,  # type: ignore[arg-type]
                env,
                ContinuousOracle("law", env.backend, env.keys),
                [near, far],
                steps=3,
                beta=0.0,  # the policy acts: it stops at once
                rng=np.random.default_rng(0),
                device=torch.device("cpu"),
                record=True,
                relabel_stop=radius,
            )

    old, new = roll(0.0), roll(3.0)
    d0 = float(new.distance[0, 0])
    assert 1.0 < d0 < 2.5 and float(new.distance[0, 1]) >= 3.0  # near: inside 3 m; far: outside
    assert new.mask.shape == (1, 2)  # both stopped on their first step
    assert int(old.targets[0, 0, 0]) != STOP  # today's label: keep walking, though the stop succeeds
    assert new.targets[0, 0].tolist() == [STOP, NO_TARGET, NO_TARGET]  # relabelled
    assert torch.equal(new.targets[0, 1], old.targets[0, 1]) and int(new.targets[0, 1, 0]) != STOP
    assert new.relabelled.tolist() == [True, False] and not old.relabelled.any()
    assert new.logits.shape == old.logits.shape
    stats = round_stats(_split(new), new.relabelled.tolist())
    assert stats["stop_labels"] == 1 and stats["relabelled_stops"] == 1 and stats["steps"] == 2
    assert round_stats(_split(old), old.relabelled.tolist())["stop_labels"] == 0
    # a nan distance (unknown) and an agent already done are never relabelled
    t = np.ones((3, 2), dtype=np.int64)
    out, hit = relabel_stops(t, np.zeros(3), np.array([1.0, np.nan, 1.0]), np.array([True, True, False]), 3.0)
    assert hit.tolist() == [True, False, False] and out[1:].tolist() == [[1, 1], [1, 1]]
    t[0, 0] = STOP  # the oracle's own STOP at the goal: labelled STOP already, not counted as relabelled
    assert not relabel_stops(t, np.zeros(3), np.ones(3), np.ones(3, dtype=bool), 3.0)[1][0]
    with pytest.raises(ConfigError, match="dagger_relabel_stop"):
        ContinuousTrainConfig(dagger_relabel_stop=-1.0)
