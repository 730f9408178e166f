"""The training loop on the grid: it learns, every mode runs, runs are deterministic, folders are complete."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from vlnkit.datasets.episode import Episode
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes
from vlnkit.training.config import TrainConfig
from vlnkit.training.testing import TinyPolicy
from vlnkit.training.trainer import Trainer


def _log(run: Path) -> list[dict[str, float]]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(run / "checkpoints" / (run / "checkpoints" / "latest").read_text().strip()
                         / "model.safetensors"))


def _train(config: TrainConfig, policy: TinyPolicy, grid: Scenes, episodes: list[Episode], run: Path,
           **kwargs: object) -> dict[str, float]:
    trainer = Trainer(config, policy, grid, episodes, run, **kwargs)  # type: ignore[arg-type]
    try:
        return trainer.fit()
    finally:
        trainer.close()


def test_teacher_forcing_reduces_the_loss(grid: Scenes, episodes: list[Episode], tmp_path: Path,
                                          make_config: Callable[..., TrainConfig],
                                          make_policy: Callable[[int], TinyPolicy]) -> None:
    run = tmp_path / "run"
    _train(make_config(iterations=40, checkpoint_every=20), make_policy(0), grid, episodes, run)
    losses = [row["loss"] for row in _log(run)]
    assert len(losses) == 40
    assert sum(losses[-5:]) / 5 < 0.7 * sum(losses[:5]) / 5
    stored = json.loads((run / "config.json").read_text())
    assert stored["agent"] == "tiny" and stored["train"]["iterations"] == 40
    assert stored["model"]["hidden_size"] == 16
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["ckpt_000020", "ckpt_000040", "latest"]
    assert (run / "checkpoint").resolve() == (run / "checkpoints" / "ckpt_000040").resolve()


@pytest.mark.parametrize("overrides", [
    {"mode": "sample", "rl_weight": 1.0, "progress_weight": 1.0, "future_weight": 0.5, "inflection": True},
    {"mode": "argmax", "optimizer": "rmsprop", "grad_clip": 0.0},
    {"mode": "teacher", "il_weight": 0.0, "rl_weight": 1.0},
])
def test_every_mode_runs_with_finite_losses(overrides: dict[str, object], grid: Scenes,
                                            episodes: list[Episode], tmp_path: Path,
                                            make_config: Callable[..., TrainConfig],
                                            make_policy: Callable[[int], TinyPolicy]) -> None:
    stats = _train(make_config(iterations=3, **overrides), make_policy(0), grid, episodes, tmp_path / "run")
    assert all(torch.isfinite(torch.tensor(v)) for v in stats.values()), stats
    if overrides.get("rl_weight"):
        assert {"rl_policy", "rl_critic", "rl_entropy", "reward"} <= set(stats)
    if overrides.get("progress_weight"):
        assert {"progress", "future"} <= set(stats)


def test_runs_are_deterministic_under_a_seed(grid: Scenes, episodes: list[Episode], tmp_path: Path,
                                             make_config: Callable[..., TrainConfig],
                                             make_policy: Callable[[int], TinyPolicy]) -> None:
    config = make_config(iterations=4, mode="sample", rl_weight=0.5)
    for name in ("a", "b"):
        _train(config, make_policy(0), grid, episodes, tmp_path / name)
    _train(make_config(iterations=4, mode="sample", rl_weight=0.5, seed=1), make_policy(0), grid, episodes,
           tmp_path / "c")
    a, b, c = (_weights(tmp_path / n) for n in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    assert _log(tmp_path / "a") == _log(tmp_path / "b")


def test_evaluation_curve_best_checkpoint_and_tensorboard(grid: Scenes, episodes: list[Episode],
                                                          tmp_path: Path,
                                                          make_config: Callable[..., TrainConfig],
                                                          make_policy: Callable[[int], TinyPolicy]) -> None:
    run = tmp_path / "run"
    config = make_config(iterations=6, eval_every=2, checkpoint_every=100, keep_checkpoints=1,
                         select_metric="sr", tensorboard=True)
    _train(config, make_policy(0), grid, episodes, run, val_episodes=episodes[:12])
    curve = json.loads((run / "curve.json").read_text())
    assert [p["iteration"] for p in curve] == [2, 4, 6]
    assert all({"sr", "spl", "ndtw"} <= set(p) for p in curve)
    best = max(curve, key=lambda p: p["sr"])  # first of the maxima wins ties
    assert (run / "checkpoint").resolve().name == f"ckpt_{best['iteration']:06d}"
    kept = {p.name for p in (run / "checkpoints").glob("ckpt_*")}
    assert kept == {"ckpt_000006", f"ckpt_{best['iteration']:06d}"}
    assert any((run / "tensorboard").glob("events.out.tfevents.*"))
    assert "val_sr" in _log(run)[1]


def test_bad_setups_are_refused_at_start(grid: Scenes, episodes: list[Episode], tmp_path: Path,
                                         make_config: Callable[..., TrainConfig],
                                         make_policy: Callable[[int], TinyPolicy]) -> None:
    with pytest.raises(ConfigError, match="val_episodes"):
        Trainer(make_config(eval_every=2), make_policy(0), grid, episodes, tmp_path / "a")
    policy = make_policy(0)
    policy.action_space = "continuous"  # type: ignore[misc]
    with pytest.raises(ConfigError, match="action_space"):
        Trainer(make_config(), policy, grid, episodes, tmp_path / "b")
    run = tmp_path / "c"
    _train(make_config(iterations=2), make_policy(0), grid, episodes, run)
    with pytest.raises(ConfigError, match=r"lr: 0\.01 -> 0\.5"):
        Trainer(make_config(iterations=4, lr=0.5), make_policy(0), grid, episodes, run)
