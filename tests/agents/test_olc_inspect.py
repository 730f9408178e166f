"""``vlnkit objects``: the objects each candidate of an OLC follower attended to, as text and PNG."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from agent_fixtures import REAL_SCANS
from typer.testing import CliRunner

from vlnkit.cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def olc_run(data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A follower+OLC trained 2 iterations on 8 val_seen episodes of two small scans."""
    from vlnkit.agents.follower import FollowerConfig
    from vlnkit.training.agents import DataSources
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.runs import run_train

    tmp = tmp_path_factory.mktemp("olc_run")
    raw = json.loads((data_root / "r2r" / "R2R_val_seen.json").read_text())
    small = [e for e in raw if e["scan"] in REAL_SCANS][:8]
    (tmp / "eps.json").write_text(json.dumps(small))
    config = TrainConfig.from_dict({"iterations": 2, "batch_size": 4, "mode": "teacher", "max_steps": 8,
                                    "eval_every": 0, "eval_episodes": 0, "checkpoint_every": 2,
                                    "device": "cpu", "cpu_threads": 1, "progress_bar": False,
                                    "tensorboard": False})
    model = FollowerConfig.from_dict({"hidden_size": 32, "objects": {"enabled": True, "size": 16,
                                                                     "object_weight": 0.1}})
    run_train("follower", tmp / "eps.json", tmp / "run", config=config, model=model,
              connectivity=data_root / "mp3d" / "connectivity",
              sources=DataSources(objects=data_root / "reverie" / "BBox"), log=lambda _: None)
    return tmp / "run", tmp / "eps.json"


@pytest.mark.realdata
def test_objects_verb_prints_weights_and_draws_them(olc_run: tuple[Path, Path], data_root: Path,
                                                    tmp_path: Path) -> None:
    run, episodes = olc_run
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert all(r["aux"] > 0 for r in log)  # the object classification loss was trained
    instr_id = json.loads(episodes.read_text())[0]["path_id"]
    result = runner.invoke(app, ["objects", str(run / "checkpoint"), "--episodes", str(episodes),
                                 "--instr-id", f"{instr_id}_0", "--connectivity",
                                 str(data_root / "mp3d" / "connectivity"), "--png", str(tmp_path / "a.png")])
    assert result.exit_code == 0, result.output
    assert "candidate 0 ->" in result.output and (tmp_path / "a.png").stat().st_size > 1000
    weights = [float(line.split()[0]) for line in result.output.splitlines()
               if line.startswith("    ") and line.split()[0][0].isdigit()]
    assert weights and all(0 < w <= 1 for w in weights)


@pytest.mark.realdata
def test_objects_verb_names_a_bad_episode_and_step(olc_run: tuple[Path, Path], data_root: Path) -> None:
    run, episodes = olc_run
    conn = ["--connectivity", str(data_root / "mp3d" / "connectivity")]
    result = runner.invoke(app, ["objects", str(run / "checkpoint"), "--episodes", str(episodes),
                                 "--instr-id", "nope_0", *conn])
    assert result.exit_code != 0 and "nope_0" in result.output
    instr_id = json.loads(episodes.read_text())[0]["path_id"]
    result = runner.invoke(app, ["objects", str(run / "checkpoint"), "--episodes", str(episodes),
                                 "--instr-id", f"{instr_id}_0", "--step", "40", *conn])
    assert result.exit_code != 0 and "--step must be" in result.output
