"""DAgger: the beta schedule, aggregation into LMDB across rounds, reloading, and faithful replay."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from safetensors.torch import load as load_bytes

from vlnkit.datasets.episode import Episode
from vlnkit.errors import DataFormatError
from vlnkit.scenes import Scenes
from vlnkit.training.config import TrainConfig
from vlnkit.training.dagger import DaggerDataset, dagger_beta, replay_rollout, split_records
from vlnkit.training.rollouts import make_env, run_rollout, step_uniforms
from vlnkit.training.testing import TinyPolicy
from vlnkit.training.trainer import Trainer

CPU = torch.device("cpu")


def test_beta_schedule() -> None:
    assert [dagger_beta(0.5, n) for n in range(4)] == [1.0, 0.5, 0.25, 0.125]
    assert dagger_beta(0.0, 0) == 0.0  # VLN-CE: p = 0 never uses the teacher
    assert dagger_beta(1.0, 7) == 1.0


def test_rounds_aggregate_into_lmdb_and_reload(grid: Scenes, episodes: list[Episode], tmp_path: Path,
                                               make_config: Callable[..., TrainConfig],
                                               make_policy: Callable[[int], TinyPolicy]) -> None:
    run = tmp_path / "run"
    config = make_config(iterations=3, mode="dagger", dagger_p=0.5, dagger_episodes=12, progress_weight=1.0)
    trainer = Trainer(config, make_policy(0), grid, episodes, run)
    sizes = []
    for it in (1, 2, 3):
        trainer.fit(until=it)
        assert trainer.dagger is not None
        sizes.append(len(trainer.dagger))
    trainer.close()
    assert sizes == [16, 32, 48]  # 12 episodes round up to two global batches of 8
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [row["beta"] for row in log] == [1.0, 0.5, 0.25]
    reopened = DaggerDataset(run / "dagger" / "rank0.lmdb")
    assert len(reopened) == 48 and [r["round"] for r in reopened.meta["rounds"]] == [0, 1, 2]
    record = reopened[47]
    n = len(record["actions"])
    assert record["distance"].shape == (n + 1,) and record["obs.geometry"].shape[0] == n
    assert record["actions"].dtype == torch.int64
    with reopened._env.begin() as txn:  # stored as safetensors bytes, not pickle
        assert load_bytes(txn.get(b"%010d" % 0)).keys() == reopened[0].keys()
    reopened.truncate(20)
    assert len(reopened) == 20 and [r["round"] for r in reopened.meta["rounds"]] == [0]
    with pytest.raises(DataFormatError, match="no record 20"):
        reopened[20]
    reopened.close()


def test_beta_one_records_the_teacher_path(grid: Scenes, episodes: list[Episode],
                                           make_policy: Callable[[int], TinyPolicy]) -> None:
    policy = make_policy(0)
    env = make_env(policy, grid, ["grid"], 4)
    u = step_uniforms([0, 1, 2], env.config.max_steps, 4)
    with torch.no_grad():
        roll = run_rollout(policy, env, episodes[:4], "dagger", u, CPU, beta=1.0, record=True)
    records = split_records(roll)
    for ep, rec in zip(episodes[:4], records, strict=True):
        assert len(rec["actions"]) == len(ep.path)  # one move per hop, then STOP
        assert rec["distance"][-1].item() == 0.0 and rec["actions"][-1].item() == 4  # STOP = K (4 slots)


def test_replay_reproduces_the_online_teacher_forced_pass(grid: Scenes, episodes: list[Episode],
                                                          make_policy: Callable[[int], TinyPolicy]) -> None:
    policy = make_policy(0)
    env = make_env(policy, grid, ["grid"], 6)
    u = step_uniforms([0], env.config.max_steps, 6)
    with torch.no_grad():
        online = run_rollout(policy, env, episodes[:6], "teacher", u, CPU, record=True)
        replay = replay_rollout(policy, split_records(online), CPU)
    assert torch.equal(online.mask, replay.mask)
    assert torch.equal(online.targets[online.mask], replay.targets[replay.mask])
    assert torch.allclose(online.logits[online.mask], replay.logits[replay.mask])
    assert torch.allclose(online.distance, replay.distance)
