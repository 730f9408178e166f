"""Proxy-task pretraining of the transformer: MLM masks and loss, SAP targets, resume, --init-from, --help."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from typer.testing import CliRunner

from vlnkit.agents import registry
from vlnkit.agents.follower import FollowerConfig
from vlnkit.agents.text import BOS, TextConfig, Vocabulary
from vlnkit.agents.transformer import TransformerAgent, TransformerConfig
from vlnkit.cli.main import app
from vlnkit.cli.train import dataclass_options
from vlnkit.datasets.episode import Episode
from vlnkit.errors import DataFormatError
from vlnkit.scenes import Scenes
from vlnkit.training.agents import load_policy
from vlnkit.training.checkpoint import seed_everything
from vlnkit.training.config import TrainConfig
from vlnkit.training.pretrain import (
    IGNORE,
    PretrainConfig,
    Pretrainer,
    generator,
    mask_id_and_maskable,
    mask_tokens,
    sap_steps,
    teacher_walk,
)
from vlnkit.training.rollouts import make_env, teacher_sequences
from vlnkit.training.testing import grid_episodes
from vlnkit.training.trainer import Trainer

runner = CliRunner()
TINY = {"text_init": "scratch", "hidden_size": 32, "heads": 2, "layers": 1, "intermediate_size": 64,
        "text_layers": 1, "dropout": 0.0}


def tiny_model(episodes: list[Episode], **overrides: object) -> TransformerConfig:
    """A small scratch-text transformer over the episodes' words."""
    words = Vocabulary.build([e.instruction for e in episodes], min_count=1).words
    text = TextConfig(vocabulary=tuple(words), glove_init=False, word_embedding_size=16)
    return TransformerConfig(text=text, **{**TINY, **overrides})  # type: ignore[arg-type]


def pretrain_config(**overrides: object) -> PretrainConfig:
    base = {"iterations": 4, "batch_size": 4, "lr": 1e-3, "checkpoint_every": 2, "progress_bar": False}
    return PretrainConfig(**{**base, **overrides})  # type: ignore[arg-type]


def _fit(trainer: Pretrainer) -> None:
    try:
        trainer.fit()
    finally:
        trainer.close()


def test_mlm_masks_exactly_the_chosen_tokens(grid: Scenes) -> None:
    episodes = grid_episodes()[:8]
    agent = TransformerAgent(tiny_model(episodes))
    env = make_env(agent, grid, ["grid"], 8)
    obs, _ = env.reset(options={"episodes": episodes})
    batch = agent.prepare(obs, torch.device("cpu"))
    mask_id, maskable = mask_id_and_maskable(agent, batch)
    ids = batch["instruction"]  # (B, L)
    words = (batch["instruction_length"] - 1).tolist()  # every real token but <EOS>
    assert mask_id == BOS and maskable.sum(1).tolist() == words
    inputs, labels, chosen = mask_tokens(ids, maskable, 0.15, mask_id, 20, generator([0, 1]))
    assert not (chosen & ~maskable).any() and chosen.any(1).all()  # real words only, one at least each
    assert torch.equal(labels != IGNORE, chosen) and torch.equal(labels[chosen], ids[chosen])
    assert torch.equal(inputs[~chosen], ids[~chosen])  # everything else is left as it was
    big = torch.randint(4, 1000, (64, 200))  # (B, L) many tokens: BERT's rates
    every = torch.ones_like(big, dtype=torch.bool)  # (B, L)
    inputs, _, chosen = mask_tokens(big, every, 0.15, 3, 1000, generator([1]))
    assert abs(float(chosen.float().mean()) - 0.15) < 0.01
    assert abs(float((inputs[chosen] == 3).float().mean()) - 0.8) < 0.03
    assert abs(float((inputs[chosen] == big[chosen]).float().mean()) - 0.1) < 0.03  # kept (or drawn again)


def test_sap_targets_are_the_shortest_path_teachers_actions(grid: Scenes) -> None:
    episodes = grid_episodes()[:6]
    agent = TransformerAgent(tiny_model(episodes)).eval()
    env = make_env(agent, grid, ["grid"], 6)
    expected = teacher_sequences(agent, env, episodes)
    with torch.no_grad():
        walk = teacher_walk(agent, env, episodes, torch.device("cpu"))
    for i, seq in enumerate(expected):
        assert walk.targets[walk.mask[:, i], i].tolist() == seq
    t = sap_steps(walk.mask, torch.tensor([0.0, 0.5, 0.999, 0.3, 0.7, 0.1]))  # (B,)
    assert all(0 <= int(t[i]) < len(seq) for i, seq in enumerate(expected))
    assert int(t[0]) == 0 and int(t[2]) == len(expected[2]) - 1


def test_mlm_loss_decreases_on_a_tiny_world(grid: Scenes, tmp_path: Path) -> None:
    episodes = grid_episodes()
    seed_everything(0)
    trainer = Pretrainer(pretrain_config(iterations=40, batch_size=8, lr=3e-3, sap_weight=0.0,
                                         checkpoint_every=40), TransformerAgent(tiny_model(episodes)),
                         grid, episodes, tmp_path)
    _fit(trainer)
    mlm = [json.loads(line)["mlm"] for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert len(mlm) == 40 and np.mean(mlm[-8:]) < 0.7 * np.mean(mlm[:8]), mlm


def test_every_task_is_drawn_and_logged(grid: Scenes, tmp_path: Path) -> None:
    episodes = grid_episodes()
    trainer = Pretrainer(pretrain_config(iterations=12, itm_weight=1.0),
                         TransformerAgent(tiny_model(episodes)), grid, episodes, tmp_path)
    _fit(trainer)
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert {"mlm", "sap", "itm"} <= {k for r in rows for k in r}
    assert all(np.isfinite(r["loss"]) for r in rows)
    stored = json.loads((tmp_path / "config.json").read_text())
    assert stored["agent"] == "transformer-pretrain" and stored["pretrain"]["mask_prob"] == 0.15


class Crash(RuntimeError):
    """Stands in for a kill in the middle of an iteration."""


def test_resume_of_a_pretrain_run_is_bit_identical(grid: Scenes, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    episodes = grid_episodes()
    config, model = pretrain_config(iterations=5), tiny_model(episodes, dropout=0.1)

    def trainer(run: Path, seed: int) -> Pretrainer:
        seed_everything(seed)
        return Pretrainer(config, TransformerAgent(model), grid, episodes, run)

    _fit(trainer(tmp_path / "straight", 0))
    original = Pretrainer.update

    def crash(self: Pretrainer, it: int) -> dict[str, float]:
        if it == 4:
            original(self, it)
            raise Crash
        return original(self, it)

    monkeypatch.setattr(Pretrainer, "update", crash)
    with pytest.raises(Crash):
        _fit(trainer(tmp_path / "crashed", 0))
    monkeypatch.undo()
    resumed = trainer(tmp_path / "crashed", 123)  # the checkpoint wins over the fresh init
    assert resumed.iteration == 2
    _fit(resumed)
    a, b = (load_file(str(tmp_path / run / "checkpoint" / "model.safetensors"))
            for run in ("straight", "crashed"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    logs = [(tmp_path / run / "log.jsonl").read_text() for run in ("straight", "crashed")]
    assert logs[0] == logs[1]


def test_init_from_loads_the_pretrained_weights_and_refuses_a_follower(grid: Scenes, tmp_path: Path) -> None:
    episodes = grid_episodes()
    model = tiny_model(episodes)
    _fit(Pretrainer(pretrain_config(iterations=2), TransformerAgent(model), grid, episodes, tmp_path / "pre"))
    pretrained = load_file(str(tmp_path / "pre" / "checkpoint" / "model.safetensors"))
    assert any(k.startswith("heads.mlm.") for k in pretrained)
    train = TrainConfig(iterations=1, batch_size=4, progress_bar=False, tensorboard=False,
                        init_from=str(tmp_path / "pre" / "checkpoint"))
    seed_everything(7)
    trainer = Trainer(train, TransformerAgent(model), grid, episodes, tmp_path / "fine")
    state = trainer.module.state_dict()
    agent_keys = {k.removeprefix("agent.") for k in pretrained if k.startswith("agent.")}
    assert agent_keys == set(state)  # the MLM head is dropped, every agent weight is loaded
    assert all(torch.equal(state[k], pretrained[f"agent.{k}"]) for k in state)
    assert any(k.startswith("text_encoder.") for k in state)
    trainer.close()
    with pytest.raises(DataFormatError, match=r"a pretrain checkpoint of 'transformer'.*--init-from"):
        load_policy(tmp_path / "pre" / "checkpoint")  # vlnkit eval on it says what to do instead
    follower = registry.make_policy("follower", FollowerConfig(text=model.text, hidden_size=16))
    _fit(Trainer(TrainConfig(iterations=1, batch_size=4, checkpoint_every=1, progress_bar=False,  # type: ignore[arg-type]
                             tensorboard=False), follower, grid, episodes, tmp_path / "follower"))
    bad = TrainConfig(iterations=1, batch_size=4, progress_bar=False, tensorboard=False,
                      init_from=str(tmp_path / "follower" / "checkpoint"))
    with pytest.raises(DataFormatError, match="checkpoint of agent 'follower', expected 'transformer'"):
        Trainer(bad, TransformerAgent(model), grid, episodes, tmp_path / "fine2")


def test_pretrain_then_fine_tune_from_the_command_line(grid: Scenes, tmp_path: Path) -> None:
    data = tmp_path / "episodes.json"
    from vlnkit.datasets.r2r import write_r2r

    write_r2r(data, grid_episodes())
    flags = ["--text-init", "scratch", "--hidden-size", "32", "--heads", "2", "--layers", "1",
             "--intermediate-size", "64", "--text-layers", "1", "--no-text-glove-init",
             "--text-word-embedding-size", "16", "--connectivity", str(grid.directory), "--batch-size", "4",
             "--no-progress-bar", "--cpu-threads", "1"]
    out = runner.invoke(app, ["pretrain", "transformer", "--episodes", str(data),
                              "--out", str(tmp_path / "pre"), "--iterations", "2", *flags])
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["train", "transformer", "--episodes", str(data),
                              "--out", str(tmp_path / "fine"), "--iterations", "1", "--no-tensorboard",
                              "--init-from", str(tmp_path / "pre" / "checkpoint"), *flags])
    assert out.exit_code == 0, out.output
    stored = json.loads((tmp_path / "fine" / "config.json").read_text())
    assert stored["train"]["init_from"].endswith("checkpoint")


def test_pretrain_help_documents_every_field() -> None:
    specs = dataclass_options(PretrainConfig) + dataclass_options(TransformerConfig)
    assert all(s.help for s in specs), [s.flag for s in specs if not s.help]
    out = runner.invoke(app, ["pretrain", "transformer", "--help"], env={"COLUMNS": "200"})
    assert out.exit_code == 0, out.output
    for spec in specs:
        assert f"--{spec.flag}" in out.output or f"--model-{spec.flag}" in out.output, spec.flag


def pretrain_ddp_worker(rank: int, world_size: int, port: int, connectivity: str, run_dir: str,
                        config: dict[str, object], model: dict[str, object]) -> None:
    """One rank of a 2-process gloo pretraining run (for ``torch.multiprocessing.spawn``)."""
    from vlnkit.training.distributed import fit_on_ranks
    from vlnkit.training.testing import local_gloo_rank

    local_gloo_rank(rank, world_size, port)
    fit_on_ranks("cpu", 0, lambda info: Pretrainer(
        PretrainConfig.from_dict(config), TransformerAgent(TransformerConfig.from_dict(model)),
        Scenes(connectivity, cache=False), grid_episodes(), run_dir, dist=info), lambda _: None, "")


def test_two_process_pretraining_equals_one_process(grid: Scenes, tmp_path: Path) -> None:
    import socket

    import torch.multiprocessing as mp

    episodes = grid_episodes()
    config, model = pretrain_config(iterations=3, mlm_weight=0.0, sap_weight=1.0), tiny_model(episodes)
    seed_everything(0)
    _fit(Pretrainer(config, TransformerAgent(model), grid, episodes, tmp_path / "single"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    mp.spawn(pretrain_ddp_worker, args=(2, port, str(grid.directory), str(tmp_path / "ddp"),
                                        config.to_dict(), model.to_dict()), nprocs=2, join=True)
    a, b = (load_file(str(tmp_path / run / "checkpoints" / "ckpt_000003" / "model.safetensors"))
            for run in ("single", "ddp"))
    seed_everything(0)
    start = TransformerAgent(model).state_dict()
    # softmax is shift-invariant: the key biases and the scorer's last biases get gradients that are
    # zero but for float noise, which Adam scales up to steps of +-lr; every other weight must agree
    noise = [k for k in a if k.endswith("key.bias") or k.startswith(("agent.score.2.", "agent.score.3."))]
    assert a.keys() == b.keys() and len(noise) < len(a) // 4
    assert all(torch.allclose(a[k], b[k], rtol=1e-5, atol=1e-6) for k in a if k not in noise)
    assert any(not torch.equal(a[k], start[k.removeprefix("agent.")]) for k in a if k.startswith("agent."))
    logged = [json.loads(line) for line in (tmp_path / "ddp" / "log.jsonl").read_text().splitlines()]
    assert len(logged) == 3  # rank 0 alone writes the run folder
