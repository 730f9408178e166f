"""Cost of VIM-Net's matching beside the follower: training and greedy-evaluation episodes/s, one run.

Times teacher-forced imitation iterations (rollout + backward + optimizer step, the body of
``Trainer.fit``) of the follower and of VIM-Net with V-mat, T-mat or both, on the same episodes
and batch, and the greedy evaluation rollout of VIM-Net with and without self-tuning (its
per-agent bookkeeping runs in Python). Prints episodes/s (median iteration after two warm-up
ones, as the machine's cores may be shared) and the ratio to the follower's.

    python benchmarks/bench_vimnet.py [--connectivity DIR] [--episodes R2R_train.json]
        [--objects reverie/BBox] [--iterations 6] [--batch-size 16] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from vlnkit.agents import registry
from vlnkit.datasets import load_episodes
from vlnkit.scenes import Scenes
from vlnkit.training.agents import DataSources, builders_for, fit_config
from vlnkit.training.checkpoint import seed_everything
from vlnkit.training.config import TrainConfig
from vlnkit.training.evaluate import greedy_trajectories
from vlnkit.training.rollouts import make_env
from vlnkit.training.trainer import Trainer

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
TRAIN: list[tuple[str, str, dict[str, Any]]] = [
    ("follower", "follower", {}),
    ("vimnet vmat", "vimnet", {"tmat": False}),
    ("vimnet tmat", "vimnet", {"vmat": False}),
    ("vimnet vmat+tmat", "vimnet", {}),
]
EVAL: list[tuple[str, str, dict[str, Any]]] = [
    ("follower", "follower", {}),
    ("vimnet no self-tuning", "vimnet", {"self_tuning": False}),
    ("vimnet self-tuning", "vimnet", {"self_tuning": True}),
]


def _policy(agent: str, overrides: dict[str, Any], episodes: list, sources: DataSources) -> tuple[Any, Any]:
    config = fit_config(registry.config_class(agent)(**overrides), episodes, sources)
    seed_everything(0)
    return registry.make_policy(agent, config), config


def train_rate(agent: str, overrides: dict[str, Any], args: argparse.Namespace, scenes: Scenes,
               episodes: list, sources: DataSources) -> float:
    """Median training episodes/s after two warm-up iterations."""
    policy, model_config = _policy(agent, overrides, episodes, sources)
    config = TrainConfig(iterations=args.iterations + 2, batch_size=args.batch_size, progress_bar=False,
                         tensorboard=False, checkpoint_every=10_000)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, policy, scenes, episodes, Path(tmp) / "run",
                          builders=builders_for(sources), model_config=model_config.to_dict())
        for it in range(1, config.iterations + 1):
            t0 = time.perf_counter()
            trainer.train_iteration(it)
            times.append(time.perf_counter() - t0)
        trainer.close()
    return args.batch_size / statistics.median(times[2:])


def eval_rate(agent: str, overrides: dict[str, Any], args: argparse.Namespace, scenes: Scenes,
              episodes: list, sources: DataSources) -> float:
    """Greedy-evaluation episodes/s over ``iterations`` batches (after one warm-up batch)."""
    policy, _ = _policy(agent, overrides, episodes, sources)
    chunk = episodes[: args.batch_size * (args.iterations + 1)]
    env = make_env(policy, scenes, sorted({e.scan for e in chunk}), args.batch_size,
                   builders=builders_for(sources))
    greedy_trajectories(policy, env, chunk[: args.batch_size], torch.device("cpu"))
    t0 = time.perf_counter()
    greedy_trajectories(policy, env, chunk[args.batch_size:], torch.device("cpu"))
    return (len(chunk) - args.batch_size) / (time.perf_counter() - t0)


def main() -> None:
    """Print each variant's episodes/s and its ratio to the follower's."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connectivity", type=Path, default=DATA / "mp3d" / "connectivity")
    parser.add_argument("--episodes", type=Path, default=DATA / "r2r" / "R2R_train.json")
    parser.add_argument("--objects", type=Path, default=DATA / "reverie" / "BBox", help="REVERIE BBox folder")
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    scenes, episodes = Scenes(args.connectivity), load_episodes(args.episodes)
    sources = DataSources(objects=args.objects)
    rows = []
    for kind, variants, rate_of in (("train", TRAIN, train_rate), ("eval", EVAL, eval_rate)):
        base = None
        for label, agent, overrides in variants:
            rate = rate_of(agent, overrides, args, scenes, episodes, sources)
            base = base or rate
            rows.append({"kind": kind, "variant": label, "episodes_per_s": round(rate, 2),
                         "vs_follower": round(rate / base, 3)})
            print(f"{kind:>5} {label:>22}: {rate:7.2f} episodes/s ({rate / base:5.3f} x the follower)")
    print(json.dumps({"threads": args.threads, "batch_size": args.batch_size, "rows": rows}))


if __name__ == "__main__":
    main()
