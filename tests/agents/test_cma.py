"""CMA and seq2seq_ce: shapes, intuition heads, previous actions, registry, `vlnkit train cma` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from vlnkit.agents import registry
from vlnkit.agents.cma import CMA, CMAConfig, Seq2SeqCE, Seq2SeqCEConfig
from vlnkit.agents.text import TextConfig
from vlnkit.errors import ConfigError

WORDS = ("walk", "left", "stop", "sofa")


def _obs(b: int = 3, heading: float = 0.0, step: int = 0) -> dict:
    rng = np.random.default_rng(0)
    return {
        "instructions": ["walk left and stop", "stop at the sofa", "walk"][:b],
        "rgb_features": rng.random((b, 1280, 9), dtype=np.float32),
        "depth_features": rng.random((b, 32, 9), dtype=np.float32),
        "heading": np.full(b, heading),
        "step": np.full(b, step),
        "done": np.zeros(b, dtype=bool),
    }


def _config(cls=CMAConfig, **kw):
    return cls(
        text=TextConfig(vocabulary=WORDS, glove_init=False), hidden_size=32, rgb_size=16, depth_size=8, **kw
    )


@pytest.mark.parametrize("cls,config_cls", [(CMA, CMAConfig), (Seq2SeqCE, Seq2SeqCEConfig)])
def test_step_scores_four_actions_and_i_minus_one_future_ones(cls, config_cls) -> None:
    torch.manual_seed(0)
    policy = cls(_config(config_cls, intuition_steps=5))
    batch = policy.prepare(_obs(), torch.device("cpu"))
    assert batch["rgb"].dtype == torch.float16 and batch["rgb"].shape == (3, 1280, 9)
    out = policy.step(batch, policy.start(batch))
    assert out.logits.shape == (3, 4) and out.future_logits.shape == (3, 4, 4)
    assert out.progress.shape == (3,) and torch.all((out.progress > 0) & (out.progress < 1))
    (out.logits.sum() + out.future_logits.sum()).backward()
    single = cls(_config(config_cls, intuition_steps=1))
    assert single.step(batch, single.start(batch)).future_logits is None


def test_previous_action_is_read_from_the_pose_change() -> None:
    policy = CMA(_config())
    dev = torch.device("cpu")
    first = policy.prepare(_obs(), dev)
    state = policy.start(first)
    assert policy.previous_actions(first, state).tolist() == [4, 4, 4]  # START
    turn = math.radians(15)
    for heading, want in ((turn, 3), (-turn % (2 * math.pi), 2), (0.0, 1)):  # right, left, forward
        later = policy.prepare(_obs(heading=heading, step=1), dev)
        assert policy.previous_actions(later, state).tolist() == [want] * 3


@pytest.mark.parametrize("cls,config_cls", [(CMA, CMAConfig), (Seq2SeqCE, Seq2SeqCEConfig)])
def test_no_instruction_ablation_keeps_every_instruction_from_the_policy(cls, config_cls) -> None:
    """Under instruction_ablation='unk' two batches that differ only in their instructions give the same
    logits and progress over several steps; with the instruction (the default) they differ."""
    dev = torch.device("cpu")
    other = {"instructions": ["stop stop sofa", "walk walk left and walk", "left"]}  # unlike _obs()'s
    for ablation in ("none", "unk"):
        torch.manual_seed(0)
        policy = cls(_config(config_cls, instruction_ablation=ablation)).eval()
        outs = []
        for obs in (_obs(), {**_obs(), **other}):
            batch = policy.prepare(obs, dev)
            state, steps = policy.start(batch), []
            for t in range(3):
                out = policy.step(policy.prepare({**obs, "step": np.full(3, t)}, dev), state)
                state = out.state
                steps.append(torch.cat([out.logits, out.progress[:, None]], -1))  # (B, 5)
            outs.append(torch.stack(steps))  # (T, B, 5)
        same = torch.equal(outs[0], outs[1])
        assert same == (ablation == "unk"), ablation
    assert batch["instruction"].tolist() == [[1, 2]] * 3  # <UNK> <EOS> for every episode
    assert batch["instruction_mask"].all() and batch["instruction_length"].tolist() == [2, 2, 2]
    with pytest.raises(ConfigError, match="instruction_ablation"):
        _config(instruction_ablation="shuffle")


def test_env_actions_round_trip_and_bad_ones_are_refused() -> None:
    policy = CMA(_config())
    a = np.array([0, 1, 2, 3])
    np.testing.assert_array_equal(policy.to_env(policy.from_env(a, {}), {}), a)
    with pytest.raises(ConfigError, match=r"0\.\.3"):
        policy.from_env(np.array([4]), {})
    with pytest.raises(ConfigError, match="rgb_features"):
        policy.prepare({"instructions": ["walk"]}, torch.device("cpu"))
    with pytest.raises(ConfigError, match="vocabulary"):
        CMA(CMAConfig())


def test_registered_as_continuous_agents() -> None:
    assert registry.agent_spec("cma").agent is CMA and registry.agent_spec("seq2seq_ce").agent is Seq2SeqCE
    assert CMA.action_space == "continuous"
    from vlnkit.cli.main import app

    result = CliRunner().invoke(app, ["train", "cma", "--help"], env={"COLUMNS": "200"})  # no truncated flags
    assert result.exit_code == 0, result.output
    for flag in ("--intuition-steps", "--oracle", "--dagger-p", "--intuition-weighting", "--egocentric-size"):
        assert flag in result.output, flag


def test_train_eval_score_end_to_end_on_a_world(small_ce_world: Path, tmp_path: Path) -> None:
    """`vlnkit train cma` (LAW, DAgger, I = 3, decaying weights), `vlnkit eval`, `vlnkit score --world`."""
    from vlnkit.cli.main import app
    from vlnkit.envs.depth_encoder import pretrain_depth_encoder, save_depth_encoder
    from vlnkit.scenes.procedural.worldmaps import WorldMaps

    w = small_ce_world
    run, sub, depth = tmp_path / "run", tmp_path / "sub.json", tmp_path / "depth.safetensors"
    house = WorldMaps(w).house(sorted(p.stem for p in (w / "houses").glob("*.json"))[0])
    save_depth_encoder(pretrain_depth_encoder([house], size=32, views=8, epochs=1)[0], depth, {})
    args = [
        "train",
        "cma",
        "--world",
        str(w),
        "--episodes",
        str(w / "r2r_ce/train/train.json.gz"),
        "--out",
        str(run),
        "--iterations",
        "2",
        "--batch-size",
        "2",
        "--mode",
        "dagger",
        "--dagger-rounds",
        "2",
        "--dagger-episodes",
        "2",
        "--oracle",
        "law",
        "--intuition-steps",
        "3",
        "--intuition-weighting",
        "decay",
        "--max-steps",
        "40",
        "--egocentric-size",
        "32",
        "--hidden-size",
        "32",
        "--no-progress-bar",
        "--egocentric-cache-dir",
        str(tmp_path / "cache"),
        "--egocentric-depth-weights",
        str(depth),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert (run / "checkpoint").is_dir()
    assert len((run / "log.jsonl").read_text().splitlines()) == 2
    val = w / "r2r_ce/val_unseen/val_unseen.json.gz"
    result = CliRunner().invoke(
        app, ["eval", str(run / "checkpoint"), "--episodes", str(val), "--out", str(sub), "--score"]
    )
    assert result.exit_code == 0, result.output
    assert '"wa"' in result.output and '"collisions"' in result.output
    result = CliRunner().invoke(app, ["score", str(sub), "--episodes", str(val), "--world", str(w)])
    assert result.exit_code == 0, result.output
    assert '"spl"' in result.output
    with (run / "log.jsonl").open("a") as handle:  # a line written after the last checkpoint (a crash)
        handle.write(json.dumps({"iteration": 7}) + "\n")
    more = CliRunner().invoke(app, [*args, "--iterations", "3"])  # resumes at update 3, DAgger round 2 kept
    assert more.exit_code == 0, more.output
    assert [json.loads(line)["iteration"] for line in (run / "log.jsonl").read_text().splitlines()] == [
        1,
        2,
        3,
    ]
    again = CliRunner().invoke(app, [*args, "--lr", "0.01"])  # the same folder, another config
    assert again.exit_code != 0 and "another run (differs in: lr)" in again.output
    bad = CliRunner().invoke(app, [*args, "--dagger-p", "0"])
    assert bad.exit_code != 0 and "dagger_p" in bad.output
