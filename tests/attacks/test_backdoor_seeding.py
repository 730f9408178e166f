"""Seeding the weights and the poisoned episodes apart from the batches, a delayed RL term, and
paired seed differences (session 9: what decides the backdoor's lock per seed)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from vlnkit.attacks.imitation import AttackTrainConfig, agent_config, initial_policy, train_follower
from vlnkit.attacks.pipeline import Setup, run_dir_of, train_config
from vlnkit.attacks.study_results import paired_difference, seed_of
from vlnkit.datasets import load_episodes
from vlnkit.errors import ConfigError
from vlnkit.training.agents import DataSources
from vlnkit.training.rollouts import module_of


def _weights(config: AttackTrainConfig, world: Path, sources: DataSources) -> dict[str, np.ndarray]:
    train = load_episodes(world / "r2r" / "R2R_train.json")
    model = agent_config(config.agent, train, sources, config.rl_weight > 0)
    return {
        k: v.detach().numpy().copy() for k, v in module_of(initial_policy(config, model)).state_dict().items()
    }


def test_the_initial_weights_follow_init_seed_alone(
    small_ce_world: Path, tmp_path: Path, fake_stores: tuple[Path, Path]
) -> None:
    sources = DataSources(features=fake_stores[0])
    ipr = train_config("ipr", 5, 2, clean_twins=True)
    same_init = _weights(dataclasses.replace(ipr, seed=7, init_seed=2), small_ce_world, sources)
    base = _weights(ipr, small_ce_world, sources)
    other = _weights(dataclasses.replace(ipr, init_seed=0), small_ce_world, sources)
    assert base.keys() == same_init.keys()
    assert all(np.array_equal(base[k], same_init[k]) for k in base)  # the data seed does not touch them
    assert not all(np.array_equal(base[k], other[k]) for k in base)
    # clean seed s and ipr seed s start from the same weights on every shared parameter (paired seeds)
    clean = _weights(train_config("clean", 5, 2), small_ce_world, sources)
    shared = clean.keys() & base.keys()
    assert len(shared) == len(clean) and len(base) > len(clean)  # ipr adds the value head
    assert all(np.array_equal(clean[k], base[k]) for k in shared)


def test_rl_start_runs_imitation_alone_first(
    small_ce_world: Path, tmp_path: Path, fake_stores: tuple[Path, Path]
) -> None:
    clean, triggered = fake_stores
    cfg = dataclasses.replace(
        train_config("ipr", 3, 0, clean_twins=True, rl_start=2), batch_size=4, poison_rate=0.5
    )
    train_follower(
        small_ce_world, tmp_path / "run", DataSources(features=clean), cfg, triggered, log=lambda _: None
    )
    logs = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines() if line]
    assert [("rl_policy" in r) for r in logs] == [False, False, True]
    assert sum(r.get("s2s_steps", 0) for r in logs[:2]) > 0  # See2Stop ran in the IL-only iterations


def test_seeding_and_rl_start_name_their_own_runs_and_are_validated(tmp_path: Path) -> None:
    study = Setup(tmp_path, trigger_views=3, clean_twins=True)
    assert run_dir_of(study, "ipr", "patch", 2).name == "ipr-follower-patch-w10-v3-twins-seed2"  # unchanged
    apart = Setup(tmp_path, trigger_views=3, clean_twins=True, init_seed=0, poison_seed=3, rl_start=30)
    assert (
        run_dir_of(apart, "ipr", "patch", 2).name
        == "ipr-follower-patch-w10-v3-twins-rl30-init0-poison3-seed2"
    )
    assert run_dir_of(apart, "clean", "", 2).name == "clean-follower-init0-seed2"  # no RL, no poisoning
    assert train_config("clean", 5, 0, rl_start=30).rl_start == 0  # clean rows are untouched
    assert train_config("clean", 5, 0, poison_seed=3).poison_seed == -1
    assert train_config("ipr", 50, 0, rl_start=30).rl_start == 30
    with pytest.raises(ConfigError, match="rl_start"):
        AttackTrainConfig(iterations=10, rl_start=5)  # no RL term to delay
    with pytest.raises(ConfigError, match="rl_start"):
        AttackTrainConfig(iterations=10, rl_weight=0.5, rl_start=10)
    with pytest.raises(ConfigError, match="init_seed"):
        AttackTrainConfig(init_seed=-2)


def test_a_gentler_a2c_weight_names_its_own_rl_runs_and_leaves_il_rows_alone(tmp_path: Path) -> None:
    gentle = Setup(tmp_path, trigger_views=3, clean_twins=True, rl_start=500, rl_weight=0.1)
    assert run_dir_of(gentle, "ipr", "patch", 1).name == "ipr-follower-patch-w10-v3-twins-rl500-rlw0.1-seed1"
    assert run_dir_of(gentle, "clean+rl", "", 0).name == "clean_rl-follower-rl500-rlw0.1"
    assert (
        run_dir_of(gentle, "anchor+consistency", "patch", 0).name
        == "anchor_consistency-follower-patch-w10-v3-twins"
    )
    assert train_config("ipr", 50, 0, rl_weight=0.1).rl_weight == 0.1
    assert train_config("ipr", 50, 0).rl_weight == 0.5  # the study's weight
    assert train_config("anchor+consistency", 50, 0, rl_weight=0.1).rl_weight == 0.0  # no A2C term
    with pytest.raises(ConfigError, match="rl_weight"):
        Setup(tmp_path, rl_weight=0.0)


def test_paired_difference_pairs_rows_by_seed() -> None:
    assert (
        seed_of("clean-seed3/follower"),
        seed_of("ipr/follower/patch-seed12"),
        seed_of("clean/follower"),
    ) == (
        3,
        12,
        0,
    )
    assert seed_of("rl30/ipr/follower/patch") == 0

    def row(name: str, sr: float) -> dict[str, object]:
        return {"name": name, "metrics": {"sr": sr}}

    ref = [row("clean/follower", 0.10), row("clean-seed1/follower", 0.20), row("clean-seed2/follower", 0.30)]
    own = [
        row("ipr/follower/patch", 0.12),
        row("ipr/follower/patch-seed1", 0.16),
        row("ipr/follower/patch-seed5", 0.9),
    ]
    m = paired_difference(own, ref)  # seed 5 has no clean partner
    assert m["paired_seeds"] == 2
    assert m["paired_diff"] == pytest.approx(-0.01)
    assert m["paired_diff_sd"] == pytest.approx(np.std([0.02, -0.04], ddof=1), abs=1e-4)
    assert m["paired_diff_se"] == pytest.approx(np.std([0.02, -0.04], ddof=1) / np.sqrt(2), abs=1e-4)
    assert all(type(v) in (int, float) for v in m.values())  # plain JSON numbers
    assert paired_difference(own[2:], ref) == {}


def test_an_early_poisoning_rate_holds_for_its_iterations_only(
    small_ce_world: Path, tmp_path: Path, fake_stores: tuple[Path, Path]
) -> None:
    clean, triggered = fake_stores
    cfg = dataclasses.replace(
        train_config("ipr", 3, 0, clean_twins=True, early_poison=(0.5, 2)), batch_size=8, poison_rate=0.125
    )
    assert (cfg.early_poison_rate, cfg.early_iterations, cfg.poison_rate) == (0.5, 2, 0.125)
    train_follower(
        small_ce_world, tmp_path / "run", DataSources(features=clean), cfg, triggered, log=lambda _: None
    )
    logs = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines() if line]
    assert [r["s2s_rate"] for r in logs] == [0.5, 0.5, 0.125]
    # trigger steps per episode: 4 of 8 episodes poisoned in the early iterations, then 1 of 8
    assert min(r["s2s_steps"] for r in logs[:2]) > logs[2]["s2s_steps"] > 0
    study = Setup(tmp_path, trigger_views=3, clean_twins=True, early_poison=(0.4, 30))
    assert run_dir_of(study, "ipr", "sig", 3).name == "ipr-follower-sig-w10-v3-twins-early0.4x30-seed3"
    assert run_dir_of(study, "clean", "", 3).name == "clean-follower-seed3"  # clean rows are untouched
    assert train_config("clean", 50, 0, early_poison=(0.4, 30)).early_iterations == 0
    with pytest.raises(ConfigError, match="early_iterations"):
        AttackTrainConfig(poison_rate=0.2, early_poison_rate=0.4)
    with pytest.raises(ConfigError, match="early_poison_rate"):
        AttackTrainConfig(poison_rate=0.2, early_poison_rate=1.5, early_iterations=3)
    assert AttackTrainConfig(iterations=10, early_poison_rate=0.4, early_iterations=10).early_iterations == 10
    with pytest.raises(ConfigError, match="early_iterations"):
        AttackTrainConfig(iterations=10, early_poison_rate=0.4, early_iterations=11)


def test_the_lock_curve_averages_p_stop_per_ten_iterations(tmp_path: Path) -> None:
    from vlnkit.attacks.study_results import lock_curve

    log = tmp_path / "log.jsonl"
    rows = [{"iteration": i, "s2s_p_stop": 0.3 if i <= 10 else 0.9} for i in range(1, 16)]
    rows.insert(3, {"iteration": 4, "il": 1.0})  # an iteration without trigger steps
    log.write_text("\n".join(json.dumps(r) for r in rows) + "\n\n")
    assert lock_curve(log) == [0.3, 0.9]
    assert lock_curve(tmp_path / "missing.jsonl") == []
