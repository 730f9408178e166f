"""A tiny panoramic policy and a made-up grid world, for tests, smoke runs and benchmarks.

``TinyPolicy`` implements the :class:`~vlnkit.agents.policy.NavPolicy` contract with a few
hundred parameters: hashed bag-of-words instruction, candidate geometry and viewpoint-id
embeddings, a GRU cell; it has every optional head (progress, value, future actions), so
every loss of the trainer can be exercised without the real models.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from vlnkit.agents.policy import Batch, StepOutput
from vlnkit.config import ConfigBase, option
from vlnkit.datasets.episode import Episode
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity

GRID_SCAN = "grid"


@dataclass(frozen=True)
class TinyConfig(ConfigBase):
    """Sizes of the tiny test policy."""

    name: ClassVar[str] = "tiny"
    hidden_size: int = option(16, help="GRU state and embedding width")
    vocab_buckets: int = option(64, help="instruction words are hashed into this many ids (0 = padding)")
    viewpoint_buckets: int = option(64, help="candidate viewpoint ids are embedded modulo this many")
    future_steps: int = option(2, help="k of the future-action head")

    def validate(self) -> None:
        self.check_positive("hidden_size", "vocab_buckets", "viewpoint_buckets", "future_steps")


def _word_id(word: str, buckets: int) -> int:
    """A stable id in [1, buckets) for a word (crc32, not Python's salted hash)."""
    return 1 + zlib.crc32(word.lower().encode()) % (buckets - 1) if buckets > 1 else 0


class TinyPolicy(nn.Module):
    """Panoramic policy: score each candidate against a GRU state; STOP is the last action."""

    name = TinyConfig.name  # the registry name, defined once by the config
    action_space = "panoramic"

    def __init__(self, config: TinyConfig | None = None) -> None:
        super().__init__()
        self.config = config or TinyConfig()
        h, k = self.config.hidden_size, self.config.future_steps
        self.words = nn.EmbeddingBag(self.config.vocab_buckets, h, mode="mean", padding_idx=0)
        self.places = nn.Embedding(self.config.viewpoint_buckets, h)
        self.geometry = nn.Linear(5, h)
        self.cell = nn.GRUCell(h, h)
        self.query = nn.Linear(h, h * (1 + k))
        self.stop = nn.Linear(h, 1 + k)
        self.progress_head = nn.Linear(h, 1)
        self.value_head = nn.Linear(h, 1)

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """Instruction word ids, candidate geometry, ids and mask as tensors."""
        texts = observations["instructions"]
        ids = [[_word_id(w, self.config.vocab_buckets) for w in t.split()] or [0] for t in texts]
        width = max(len(row) for row in ids)
        words = np.zeros((len(ids), width), dtype=np.int64)  # (B, L) 0 = padding
        for b, row in enumerate(ids):
            words[b, : len(row)] = row
        rel_h = observations["candidate_rel_heading"]  # (B, K)
        rel_e = observations["candidate_rel_elevation"]  # (B, K)
        geometry = np.stack([np.sin(rel_h), np.cos(rel_h), np.sin(rel_e), np.cos(rel_e),
                             observations["candidate_distance"]], axis=-1)  # (B, K, 5)
        return {
            "words": torch.from_numpy(words).to(device),  # (B, L) int64
            "geometry": torch.from_numpy(geometry.astype(np.float32)).to(device),  # (B, K, 5)
            "places": torch.from_numpy(np.maximum(observations["candidate_viewpoint"], 0)
                                       % self.config.viewpoint_buckets).to(device),  # (B, K) int64
            "mask": torch.from_numpy(observations["candidate_mask"].copy()).to(device),  # (B, K) bool
        }

    def start(self, batch: Batch) -> torch.Tensor:
        """The mean word embedding: the initial GRU state (B, H)."""
        return self.words(batch["words"])  # (B, H)

    def step(self, batch: Batch, state: torch.Tensor) -> StepOutput:
        """Score K candidates + STOP for now and for the next k steps."""
        cand = torch.tanh(self.geometry(batch["geometry"])) + self.places(batch["places"])  # (B, K, H)
        mask = batch["mask"]  # (B, K)
        pooled = (cand * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1)  # (B, H)
        h = self.cell(pooled, state)  # (B, H)
        b, n = h.shape[0], 1 + self.config.future_steps
        queries = self.query(h).view(b, n, -1)  # (B, 1+k, H)
        scores = torch.einsum("bnh,bkh->bnk", queries, cand)  # (B, 1+k, K)
        scores = scores.masked_fill(~mask[:, None, :], float("-inf"))
        logits = torch.cat([scores, self.stop(h)[..., None]], dim=-1)  # (B, 1+k, K+1)
        return StepOutput(
            logits=logits[:, 0], state=h,
            progress=torch.sigmoid(self.progress_head(h)).squeeze(-1),  # (B,)
            value=self.value_head(h).squeeze(-1),  # (B,)
            future_logits=logits[:, 1:],  # (B, k, K+1)
        )

    def to_env(self, actions: torch.Tensor, observations: dict[str, Any]) -> np.ndarray:
        """Index K (the last) is STOP (-1 in the env); others are candidate indices."""
        a = actions.detach().cpu().numpy().astype(np.int64)  # (B,)
        k = observations["candidate_mask"].shape[1]
        return np.where(a >= k, -1, a)

    def from_env(self, env_actions: np.ndarray, observations: dict[str, Any]) -> torch.Tensor:
        """The env's STOP (-1) becomes index K."""
        k = observations["candidate_mask"].shape[1]
        a = np.asarray(env_actions, dtype=np.int64)
        return torch.from_numpy(np.where(a < 0, k, a))


class StopWhereFeaturesExceed(TinyPolicy):
    """A scripted TinyPolicy: STOP where the panorama's largest feature exceeds ``threshold``, else the
    first candidate (for tests of trigger injection and Att-SR on fake feature stores)."""

    threshold: ClassVar[float] = 0.5

    def prepare(self, observations: dict[str, Any], device: torch.device) -> Batch:
        """TinyPolicy's batch plus ``trig``: (B,) whether the panorama exceeds the threshold."""
        batch = super().prepare(observations, device)
        batch["trig"] = torch.from_numpy(observations["view_features"].max(axis=(1, 2)) > self.threshold)
        return batch

    def step(self, batch: Batch, state: torch.Tensor) -> StepOutput:
        """Logits that pick STOP where ``trig`` holds and candidate 0 elsewhere."""
        out = super().step(batch, state)
        logits = torch.where(torch.isfinite(out.logits), torch.zeros_like(out.logits), out.logits)
        logits[:, 0] = 1.0
        logits[:, -1] = torch.where(batch["trig"], 5.0, -5.0)
        return StepOutput(logits=logits, state=out.state)


def grid_scenes(directory: str | Path, size: int = 3, spacing: float = 2.0) -> Scenes:
    """A ``size x size`` grid scan (4-neighbour edges, ``spacing`` metres) written to ``directory``."""
    n = size * size
    names = [f"v{i}" for i in range(n)]
    positions = np.array([[(i % size) * spacing, (i // size) * spacing, 0.0] for i in range(n)])
    edges = np.zeros((n, n), dtype=bool)
    for i in range(n):
        if i % size < size - 1:
            edges[i, i + 1] = edges[i + 1, i] = True
        if i + size < n:
            edges[i, i + size] = edges[i + size, i] = True
    write_connectivity(directory, GRID_SCAN, connectivity_records(names, positions, edges))
    return Scenes(directory, cache=False)


def grid_episodes(size: int = 3, *, seed: int = 0, count: int | None = None) -> list[Episode]:
    """Episodes between distinct viewpoints of the grid ("walk to vG"), R2R-style ids."""
    rng = np.random.default_rng(seed)
    n = size * size
    pairs = [(s, g) for s in range(n) for g in range(n) if s != g]
    order = rng.permutation(len(pairs))[: count or len(pairs)]
    out = []
    for path_id, j in enumerate(order.tolist()):
        s, g = pairs[j]
        path = _grid_path(s, g, size)
        out.append(Episode(
            instr_id=f"{path_id}_0", scan=GRID_SCAN, instruction=f"walk to v{g} and stop",
            heading=float(rng.integers(0, 12)) * np.pi / 6, path=tuple(f"v{i}" for i in path),
            goal=f"v{g}", path_id=path_id, instr_index=0, distance=2.0 * (len(path) - 1),
        ))
    return out


def _grid_path(start: int, goal: int, size: int) -> list[int]:
    """A shortest 4-neighbour path on the grid: first along x, then along y."""
    path = [start]
    x, y = start % size, start // size
    gx, gy = goal % size, goal // size
    while x != gx:
        x += 1 if gx > x else -1
        path.append(y * size + x)
    while y != gy:
        y += 1 if gy > y else -1
        path.append(y * size + x)
    return path


def local_gloo_rank(rank: int, world_size: int, port: int) -> None:
    """Make this process ``rank`` of a local CPU (gloo) group, as torchrun would, with one torch thread;
    ``fit_on_ranks`` then joins the group."""
    import os

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world_size), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)


def ddp_worker(rank: int, world_size: int, port: int, connectivity: str, run_dir: str,
               config: dict[str, Any]) -> None:
    """One rank of a tiny gloo DDP run on the grid (for ``torch.multiprocessing.spawn``)."""
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.distributed import fit_on_ranks
    from vlnkit.training.trainer import Trainer

    local_gloo_rank(rank, world_size, port)
    fit_on_ranks("cpu", 0, lambda info: Trainer(TrainConfig.from_dict(config), TinyPolicy(),
                                                Scenes(connectivity, cache=False), grid_episodes(), run_dir,
                                                dist=info), lambda _: None, "")


def tiny_run(connectivity: str, run_dir: str, config: dict[str, Any],
             model: dict[str, Any] | None = None) -> None:
    """Train on the grid into ``run_dir`` (resuming a run there), seeded init: the tiny policy, or the
    registered agent that ``model`` (a config's ``to_dict``) names."""
    from vlnkit.agents.registry import make_policy
    from vlnkit.training.checkpoint import seed_everything
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.trainer import Trainer

    seed_everything(0)
    policy = TinyPolicy() if model is None else make_policy(model["name"], model)
    trainer = Trainer(TrainConfig.from_dict(config), policy, Scenes(connectivity, cache=False),  # type: ignore[arg-type]
                      grid_episodes(), run_dir)
    try:
        trainer.fit()
    finally:
        trainer.close()


def kill_tiny_run(connectivity: str, run_dir: Path, config: dict[str, Any],
                  model: dict[str, Any] | None = None, *, after: str = "ckpt_000005",
                  timeout_s: float = 120.0) -> tuple[int, str]:
    """Start :func:`tiny_run` in a subprocess, ``kill -9`` it once checkpoint ``after`` is written.

    Returns the subprocess's return code and the checkpoint ``latest`` named when it died.
    """
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    argv = [sys.executable, "-m", "vlnkit.training.testing", connectivity, str(run_dir), json.dumps(config)]
    proc = subprocess.Popen(argv + ([json.dumps(model)] if model is not None else []))
    latest = run_dir / "checkpoints" / "latest"
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        if latest.is_file() and latest.read_text().strip() >= after:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.005)
    proc.wait()
    return proc.returncode, latest.read_text().strip()


if __name__ == "__main__":  # python -m vlnkit.training.testing CONNECTIVITY RUN_DIR CONFIG_JSON [MODEL_JSON]
    import json
    import sys

    tiny_run(sys.argv[1], sys.argv[2], json.loads(sys.argv[3]),
             json.loads(sys.argv[4]) if len(sys.argv) > 4 else None)
