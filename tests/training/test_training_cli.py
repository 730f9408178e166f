"""``vlnkit train`` / ``vlnkit eval`` end to end on the grid: a run, a submission, and its scores."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from vlnkit.agents import registry
from vlnkit.cli.train import dataclass_options, register
from vlnkit.config import field_docs
from vlnkit.datasets.r2r import write_r2r
from vlnkit.datasets.submission import read_submission
from vlnkit.evaluation import score_submission
from vlnkit.scenes import Scenes
from vlnkit.training.config import TrainConfig
from vlnkit.training.testing import TinyConfig, TinyPolicy, grid_episodes

runner = CliRunner()


@pytest.fixture
def app(monkeypatch: pytest.MonkeyPatch) -> typer.Typer:
    """An app with the training verbs and the tiny agent registered."""
    monkeypatch.setitem(registry.AGENTS, TinyConfig.name, registry.AgentSpec.of(TinyPolicy, TinyConfig))
    monkeypatch.setenv("COLUMNS", "200")
    main = typer.Typer(pretty_exceptions_enable=False)
    main.command("noop")(lambda: None)
    register(main)
    return main


def test_every_config_field_is_a_documented_option() -> None:
    docs = field_docs(TrainConfig)
    specs = dataclass_options(TrainConfig)
    assert {s.path[0] for s in specs} == {f.name for f in dataclasses.fields(TrainConfig)}
    assert all(docs[s.path[0]] for s in specs), [s.flag for s in specs if not docs[s.path[0]]]
    assert docs["lr"] == "Learning rate."
    follower = {s.flag: s.help for s in dataclass_options(registry.config_class("follower"))}
    assert "text-vocabulary" not in follower and follower["text-glove-init"]
    assert all(follower.values())


def test_help_lists_agents_and_documents_options(app: typer.Typer) -> None:
    out = runner.invoke(app, ["train", "--help"])
    assert out.exit_code == 0 and "follower" in out.output and "seq2seq" in out.output
    assert "speaker" not in out.output  # not a navigation policy
    out = runner.invoke(app, ["train", "tiny", "--help"])
    assert out.exit_code == 0
    for flag in ("--dagger-p", "--rl-weight", "--hidden-size", "--future-steps", "--objects", "--features"):
        assert flag in out.output
    assert "Learning rate." in out.output


def test_unknown_agent_and_bad_values_are_refused(app: typer.Typer, tmp_path: Path) -> None:
    out = runner.invoke(app, ["train", "folower", "--episodes", "x", "--out", "y"])
    said = " ".join(out.output.replace("│", " ").split())  # the error box wraps long lines
    assert out.exit_code == 2 and "unknown agent 'folower'" in said and "did you mean 'follower'" in said
    assert "follower," in said.split("known:")[1]  # the known agents are listed
    out = runner.invoke(app, ["train", "tiny", "--episodes", "x", "--out", str(tmp_path), "--lr", "-1"])
    assert "TrainConfig.lr: expected a positive number, got -1.0" in str(out.exception)


def test_train_then_eval_writes_a_submission_that_scores(app: typer.Typer, grid: Scenes,
                                                         tmp_path: Path) -> None:
    episodes = grid_episodes()
    train_file, val_file = tmp_path / "train.json", tmp_path / "val.json"
    write_r2r(train_file, episodes[:60])
    write_r2r(val_file, episodes[60:])
    run = tmp_path / "run"
    common = ["--connectivity", str(grid.directory)]
    args = ["train", "tiny", "--episodes", str(train_file), "--out", str(run), *common, "--iterations", "8",
            "--batch-size", "4", "--lr", "0.01", "--eval-every", "4", "--val-episodes", str(val_file),
            "--no-progress-bar", "--no-tensorboard", "--hidden-size", "8", "--mode", "sample"]
    out = runner.invoke(app, args)
    assert out.exit_code == 0, out.output
    stored = json.loads((run / "config.json").read_text())
    assert stored["model"]["hidden_size"] == 8 and stored["train"]["mode"] == "sample"
    assert [p["iteration"] for p in json.loads((run / "curve.json").read_text())] == [4, 8]
    sub = tmp_path / "sub.json"
    out = runner.invoke(app, ["eval", str(run / "checkpoint"), "--episodes", str(val_file), "--out", str(sub),
                              *common, "--score"])
    assert out.exit_code == 0, out.output
    _, summary = score_submission(read_submission(sub), episodes[60:], grid)
    assert summary["num_episodes"] == 12
    assert json.loads(out.output[out.output.index("{"):])["sr"] == summary["sr"]
    steps = tmp_path / "steps.json"  # --world gives the connectivity (WORLD/connectivity); steps recorded
    out = runner.invoke(app, ["eval", str(run / "checkpoint"), "--episodes", str(val_file), "--out",
                              str(steps), "--world", str(grid.directory.parent), "--record-steps"])
    assert out.exit_code == 0, out.output
    records = json.loads(steps.read_text())
    assert read_submission(steps) == read_submission(sub)
    assert all(len(r["steps"]) == len(r["trajectory"]) and r["steps"][0]["scores"] for r in records)
    out = runner.invoke(app, args)  # the same command again: the finished run is resumed, nothing to do
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, [*args[:-2], "--mode", "teacher"])
    assert "different config" in str(out.exception) and "mode: 'sample' -> 'teacher'" in str(out.exception)
    out = runner.invoke(app, [*args, "--future-steps", "3"])
    assert "model.future_steps: 2 -> 3" in str(out.exception)
    stored["model"].pop("future_steps")  # a run written before the field existed: it takes the default
    (run / "config.json").write_text(json.dumps(stored))
    out = runner.invoke(app, args)
    assert out.exit_code == 0, out.output


def test_rl_without_a_critic_is_refused_at_start(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "vlnkit.cli.main", "train", "seq2seq",
         "--episodes", str(tmp_path / "none.json"),
         "--out", str(tmp_path / "run"), "--rl-weight", "1"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert "needs a critic: add --value-head" in proc.stderr
