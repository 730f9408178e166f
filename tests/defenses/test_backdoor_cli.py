"""``vlnkit defend`` / ``vlnkit attack`` refuse a model whose hash does not match before loading it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file
from typer.testing import CliRunner

from vlnkit.cli.main import app
from vlnkit.defenses.loading import record_digest

runner = CliRunner()


def _model(tmp_path: Path) -> Path:
    ckpt = tmp_path / "run" / "checkpoint"
    ckpt.mkdir(parents=True)
    save_file({"w": torch.zeros(3)}, str(ckpt / "model.safetensors"))
    return ckpt


def test_defend_scan_refuses_a_hash_mismatch(tmp_path: Path) -> None:
    ckpt = _model(tmp_path)
    result = runner.invoke(
        app, ["defend", "scan", str(ckpt), "--study", str(tmp_path / "s"), "--sha256", "0" * 64]
    )
    assert result.exit_code == 2
    assert "does not match the recorded" in result.output


def test_attack_eval_refuses_a_model_changed_after_recording(tmp_path: Path) -> None:
    ckpt = _model(tmp_path)
    record_digest(ckpt)
    save_file({"w": torch.ones(3)}, str(ckpt / "model.safetensors"))  # swapped after it was vetted
    result = runner.invoke(app, ["attack", "eval", str(ckpt), "--study", str(tmp_path / "s")])
    assert result.exit_code == 2 and "SHA-256" in result.output
    result = runner.invoke(
        app, ["attack", "eval", str(ckpt), "--study", str(tmp_path / "s"), "--trigger", "ball"]
    )
    assert result.exit_code == 2 and "yoga_ball" in result.output  # unknown trigger: a hint


def test_attack_train_passes_the_trigger_views_and_twins_to_the_study(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vlnkit.attacks.pipeline as pipeline

    seen: dict[str, object] = {}

    def fake_run_row(setup, recipe, trigger, agent):  # type: ignore[no-untyped-def]
        seen.update(
            views=setup.trigger_views, twins=setup.clean_twins, recipe=recipe, trigger=trigger, agent=agent
        )
        seen["early"] = setup.early_poison
        return {"att_sr": 1.0}, {}

    monkeypatch.setattr(pipeline, "run_row", fake_run_row)
    args = ["attack", "train", "--study", str(tmp_path), "--recipe", "ipr", "--trigger", "patch"]
    result = runner.invoke(app, [*args, "--trigger-views", "3", "--clean-twins"])
    assert result.exit_code == 0, result.output
    assert seen == {
        "views": 3,
        "twins": True,
        "recipe": "ipr",
        "trigger": "patch",
        "agent": "follower",
        "early": (0.0, 0),
    }
    early = runner.invoke(app, [*args, "--early-poison-rate", "0.4", "--early-iterations", "30"])
    assert early.exit_code == 0, early.output
    assert seen["early"] == (0.4, 30)
    assert runner.invoke(app, args).exit_code == 0
    assert seen["views"] == 1 and seen["twins"] is False  # the library defaults
    assert runner.invoke(app, [*args, "--agent", "transformer"]).exit_code == 0
    assert seen["agent"] == "transformer"
    seen.clear()
    wrong = runner.invoke(app, [*args, "--agent", "transformr"])
    assert wrong.exit_code == 2 and "did you mean 'transformer'" in wrong.output and not seen
    bad = runner.invoke(app, [*args, "--trigger-views", "7"])
    assert bad.exit_code != 0 and "count must be in" in bad.output
