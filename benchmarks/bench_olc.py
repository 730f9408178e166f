"""Training cost of the follower's object modules beside the plain follower: same episodes and batch, one run.

Times teacher-forced imitation iterations (rollout + backward + optimizer step, the body of
``Trainer.fit``) on real R2R with REVERIE objects: the follower with the pooled object vector,
+ OLC, + OLC without the summary, + OLC with object classification, and the transformer with and
without object tokens; prints each one's median seconds per iteration (after two warm-up ones,
as this machine's cores are shared) and its ratio to the follower's.

    python benchmarks/bench_olc.py [--data ../shared/data] [--iterations 6] [--batch-size 64]
"""

from __future__ import annotations

import argparse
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
from vlnkit.training.trainer import Trainer

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
OLC = {"enabled": True}
VARIANTS: list[tuple[str, str, dict[str, Any]]] = [
    ("follower (pooled objects)", "follower", {}),
    ("follower+olc", "follower", {"objects": OLC}),
    ("follower+olc-summary", "follower", {"objects": {**OLC, "summary": False}}),
    ("follower+olc+aux", "follower", {"objects": {**OLC, "object_weight": 0.1}}),
    ("transformer scratch", "transformer", {"text_init": "scratch"}),
    ("transformer scratch+objtf", "transformer", {"text_init": "scratch", "objects": OLC}),
]


def seconds_per_iteration(agent: str, values: dict[str, Any], args: argparse.Namespace) -> float:
    """Median seconds of one training iteration of ``agent`` built from ``values``."""
    train = load_episodes(args.data / "r2r" / "R2R_train.json")
    sources = DataSources(objects=args.data / "reverie" / "BBox")
    model = fit_config(registry.config_class(agent).from_dict(values), train, sources)
    seed_everything(0)
    policy = registry.make_policy(agent, model)
    config = TrainConfig.from_dict({"iterations": args.iterations + 2, "batch_size": args.batch_size,
                                    "mode": "teacher", "max_steps": 15, "eval_every": 0, "eval_episodes": 0,
                                    "checkpoint_every": 10**6, "tensorboard": False, "device": "cpu",
                                    "cpu_threads": args.threads, "progress_bar": False})
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, policy, Scenes(args.data / "mp3d" / "connectivity"), train,  # type: ignore[arg-type]
                          Path(tmp) / "run", builders=builders_for(sources), model_config=model.to_dict())
        try:
            for it in range(1, args.iterations + 3):
                t0 = time.perf_counter()
                trainer.train_iteration(it)
                times.append(time.perf_counter() - t0)
        finally:
            trainer.close()
    return statistics.median(times[2:])  # the first iterations build the object tables


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=DATA)
    p.add_argument("--iterations", type=int, default=6)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    base = None
    print(f"| variant | s/iteration (batch {args.batch_size}) | x follower |\n|---|---:|---:|")
    for label, agent, values in VARIANTS:
        sec = seconds_per_iteration(agent, values, args)
        base = base or sec
        print(f"| {label} | {sec:.3f} | {sec / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
