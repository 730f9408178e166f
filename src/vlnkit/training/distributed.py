"""Data parallelism with ``torch.distributed``: gloo on CPU, NCCL on GPU, started by ``torchrun``.

Every rank runs the same loop on a disjoint, contiguous shard of each global batch; DDP
all-reduces the gradients; only rank 0 writes the run folder. Outside ``torchrun`` (no
``WORLD_SIZE`` in the environment) everything here is a no-op for a single process.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from vlnkit.errors import ConfigError
from vlnkit.paths import check_device

CPU = torch.device("cpu")


@dataclass(frozen=True)
class DistInfo:
    """This process's place among the ranks, and its device."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = CPU

    @property
    def is_main(self) -> bool:
        """Whether this process writes the run folder."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """Whether more than one process shares the work."""
        return self.world_size > 1


def pick_device(choice: str, local_rank: int = 0) -> torch.device:
    """``auto``: cuda:local_rank when available, else cpu; an unknown form or missing GPU: ConfigError."""
    check_device(choice)
    if choice == "cpu" or (choice == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if choice == "mps":
        if not torch.backends.mps.is_available():
            raise ConfigError("--device mps: no Apple MPS device is available here; use cpu or auto")
        return torch.device("mps")
    if not torch.cuda.is_available():
        raise ConfigError(f"--device {choice}: no GPU is visible (torch.cuda.is_available() is False); "
                          "use cpu or auto")
    index = int(choice.partition(":")[2] or local_rank)
    if index >= torch.cuda.device_count():
        raise ConfigError(f"--device {choice}: only {torch.cuda.device_count()} GPU(s) are visible")
    return torch.device("cuda", index)


def init_distributed(device_choice: str = "auto") -> DistInfo:
    """Join the process group described by torchrun's environment, or stay a single process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(device_choice, local)
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistInfo(rank=rank, world_size=world, local_rank=local, device=device)


def shutdown(info: DistInfo) -> None:
    """Leave the process group (if this process joined one)."""
    if info.distributed and dist.is_initialized():
        dist.destroy_process_group()


def fit_on_ranks(
    device_choice: str,
    seed: int,
    make_trainer: Callable[[DistInfo], Any],
    log: Callable[[str], None],
    done: str,
) -> dict[str, float]:
    """Seed, build a trainer for this rank, fit it, close it and leave the process group; rank 0
    logs ``done``. The trainer's ``fit()`` returns the final statistics; ``close()`` flushes its log."""
    from vlnkit.training.checkpoint import seed_everything

    info = init_distributed(device_choice)
    try:
        seed_everything(seed)
        stats = _fit_and_close(make_trainer(info))
        leave_together(info)
    finally:
        shutdown(info)
    if info.is_main:
        log(done)
    return stats


def _fit_and_close(trainer: Any) -> dict[str, float]:
    try:
        stats: dict[str, float] = trainer.fit()
    finally:
        trainer.close()
    return stats


def leave_together(info: DistInfo) -> None:
    """Before a finished rank leaves the group: free what holds the group, then wait for every rank.

    Without this, a 2-rank gloo run whose rank 1 finished first sometimes died in rank 1 with
    SIGABRT ("terminate called without an active exception"; once in 39 runs of a bare DDP loop,
    once in a full test run). The likely cause: a DDP wrapper still holds the group after
    ``destroy_process_group``, so gloo tears it down at interpreter exit while rank 0 is busy.
    """
    if info.distributed:
        gc.collect()  # the trainer (and its DDP wrapper) may sit in a reference cycle
        dist.barrier()


def wrap(module: nn.Module, info: DistInfo) -> nn.Module:
    """``module`` in DDP when distributed (unused parameters allowed: heads a loss may skip)."""
    if not info.distributed:
        return module
    ids = [info.device.index] if info.device.type == "cuda" else None
    return DistributedDataParallel(module, device_ids=ids, find_unused_parameters=True)


def shard_bounds(global_size: int, info: DistInfo) -> tuple[int, int]:
    """(offset, size) of this rank's contiguous shard of a global batch."""
    if global_size % info.world_size:
        raise ConfigError(f"TrainConfig.batch_size: expected a multiple of the world size "
                          f"{info.world_size}, got {global_size}")
    size = global_size // info.world_size
    return info.rank * size, size


def gather_objects(value: Any, info: DistInfo) -> list[Any]:
    """Every rank's ``value`` (JSON-like data), in rank order."""
    if not info.distributed:
        return [value]
    out: list[Any] = [None] * info.world_size
    dist.all_gather_object(out, value)
    return out


def sum_stats(stats: dict[str, float], info: DistInfo) -> dict[str, float]:
    """Sum each statistic over the ranks (every rank must report the same keys)."""
    if not info.distributed or not stats:
        return stats
    keys = sorted(stats)
    values = torch.tensor([stats[k] for k in keys], dtype=torch.float64, device=info.device)
    dist.all_reduce(values)
    return dict(zip(keys, values.tolist(), strict=True))


def barrier(info: DistInfo) -> None:
    """Wait for every rank."""
    if info.distributed:
        dist.barrier()
