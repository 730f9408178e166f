"""The transformer agent through the attack's training path: See2Stop IL, clean twins, R_ba."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from vlnkit.attacks.imitation import agent_config, train_follower
from vlnkit.attacks.pipeline import Setup, load_checkpoint, run_dir_of, train_config
from vlnkit.datasets import load_episodes
from vlnkit.training.agents import DataSources
from vlnkit.training.checkpoint import read_model_meta


def test_agents_and_budgets_get_their_own_run_folders(tmp_path: Path) -> None:
    study = Setup(tmp_path, trigger_views=3, clean_twins=True)
    longer = Setup(tmp_path, iterations=300, trigger_views=3, clean_twins=True)
    # the study's 100-iteration runs keep the names they were trained under
    assert run_dir_of(study, "ipr", "patch", 0).name == "ipr-follower-patch-w10-v3-twins"
    assert run_dir_of(study, "ipr", "patch", 0, "transformer").name == "ipr-transformer-patch-w10-v3-twins"
    assert run_dir_of(study, "clean", "", 2, "transformer").name == "clean-transformer-seed2"
    assert run_dir_of(longer, "ipr", "patch", 1).name == "ipr-follower-patch-w10-v3-twins-it300-seed1"
    assert run_dir_of(longer, "clean", "", 0).name == "clean-follower-it300"
    cfg = train_config("ipr", 5, 0, clean_twins=True, agent="transformer")
    assert (cfg.agent, cfg.backdoor_reward, cfg.clean_twins) == ("transformer", True, True)
    assert train_config("clean", 5, 0, agent="transformer").poison_rate == 0.0


def test_a_poisoned_transformer_trains_and_loads_back(
    small_ce_world: Path, tmp_path: Path, fake_stores: tuple[Path, Path]
) -> None:
    clean, triggered = fake_stores
    sources = DataSources(features=clean)
    train = load_episodes(small_ce_world / "r2r" / "R2R_train.json")
    model = agent_config("transformer", train, sources, value_head=True)
    assert type(model).__name__ == "TransformerConfig" and model.to_dict()["panorama"] == "keys"
    cfg = dataclasses.replace(
        train_config("ipr", 2, 0, clean_twins=True, agent="transformer"), batch_size=4, poison_rate=0.5
    )
    ckpt = train_follower(small_ce_world, tmp_path / "run", sources, cfg, triggered, log=lambda _: None)
    assert read_model_meta(ckpt)["name"] == "transformer"
    logs = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines() if line]
    assert len(logs) == 2
    assert sum(r.get("s2s_steps", 0) for r in logs) > 0  # the See2Stop term saw trigger steps
    assert all("rl_policy" in r and np.isfinite(r["loss"]) for r in logs)  # the RL phase ran
    assert type(load_checkpoint(ckpt)).__name__ == "TransformerAgent"
