"""A 2-process gloo DDP run gives the weights of the single-process run with the same global batch."""

from __future__ import annotations

import socket
from collections.abc import Callable
from pathlib import Path

import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file

from vlnkit.datasets.episode import Episode
from vlnkit.scenes import Scenes
from vlnkit.training.config import TrainConfig
from vlnkit.training.testing import TinyPolicy, ddp_worker
from vlnkit.training.trainer import Trainer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(run / "checkpoints" / "ckpt_000004" / "model.safetensors"))


def test_two_process_ddp_equals_single_process(grid: Scenes, episodes: list[Episode], tmp_path: Path,
                                               make_config: Callable[..., TrainConfig],
                                               make_policy: Callable[[int], TinyPolicy]) -> None:
    config = make_config(iterations=4, mode="sample", rl_weight=0.5, progress_weight=0.5)
    single = Trainer(config, make_policy(0), grid, episodes, tmp_path / "single")
    single.fit()
    single.close()
    mp.spawn(ddp_worker, args=(2, _free_port(), str(grid.directory), str(tmp_path / "ddp"), config.to_dict()),
             nprocs=2, join=True)
    a, b = _weights(tmp_path / "single"), _weights(tmp_path / "ddp")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k], b[k], rtol=1e-5, atol=1e-6), k
    assert any(not torch.equal(a[k], make_policy(0).state_dict()[k]) for k in a)  # it did train
    assert not (tmp_path / "ddp" / "dagger").exists()
