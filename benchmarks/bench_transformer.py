"""Training throughput of the transformer agent beside the follower: same episodes, same batch, one run.

Times teacher-forced imitation iterations (rollout + backward + optimizer step, the body of
``Trainer.fit``) of the follower and of transformer variants (MiniLM-L6 fine-tuned, its lowest 4
layers frozen or all of it, float32 or under bfloat16 autocast, text from scratch, RecBERT-style
recurrent history; views as tokens or as keys only) on the same training episodes, and prints
each one's episodes/s and seconds per iteration (median iteration after two warm-up ones, as this
machine's two cores are shared) and its ratio to the follower's (the first variant run).

    python benchmarks/bench_transformer.py [--connectivity DIR] [--episodes R2R_train.json]
        [--objects reverie/BBox] [--iterations 6] [--batch-size 16] [--threads 1] [--variants LABEL ...]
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
from vlnkit.training.trainer import Trainer

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
VARIANTS: list[tuple[str, str, dict[str, Any]]] = [
    ("follower", "follower", {}),
    ("transformer minilm", "transformer", {"text_init": "minilm"}),
    ("transformer minilm keys", "transformer", {"text_init": "minilm", "panorama": "keys"}),
    ("transformer minilm keys frozen4", "transformer",
     {"text_init": "minilm", "panorama": "keys", "text_frozen_layers": 4}),
    ("transformer minilm keys frozen", "transformer",
     {"text_init": "minilm", "panorama": "keys", "freeze_text": True}),
    ("transformer minilm keys frozen4 bf16", "transformer",
     {"text_init": "minilm", "panorama": "keys", "text_frozen_layers": 4, "precision": "bfloat16"}),
    ("transformer minilm keys frozen bf16", "transformer",
     {"text_init": "minilm", "panorama": "keys", "freeze_text": True, "precision": "bfloat16"}),
    ("transformer scratch keys", "transformer", {"text_init": "scratch", "panorama": "keys"}),
    ("transformer recurrent keys", "transformer",
     {"text_init": "scratch", "history": "recurrent", "panorama": "keys"}),
]


def train_rate(agent: str, overrides: dict[str, Any], args: argparse.Namespace, scenes: Scenes,
               episodes: list, sources: DataSources) -> tuple[float, int]:
    """Median episodes/s of training iterations after two warm-up ones, and the parameter count."""
    model_config = fit_config(registry.config_class(agent)(**overrides), episodes, sources)
    seed_everything(0)
    policy = registry.make_policy(agent, model_config)
    config = TrainConfig(iterations=args.iterations + 2, batch_size=args.batch_size, progress_bar=False,
                         tensorboard=False, checkpoint_every=10_000)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, policy, scenes, episodes, Path(tmp) / "run",  # type: ignore[arg-type]
                          builders=builders_for(sources), model_config=model_config.to_dict())
        for it in range(1, config.iterations + 1):
            t0 = time.perf_counter()
            trainer.train_iteration(it)
            times.append(time.perf_counter() - t0)
        trainer.close()
    return args.batch_size / statistics.median(times[2:]), sum(p.numel() for p in policy.parameters())


def main() -> None:
    """Print each variant's training episodes/s and its ratio to the follower's."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connectivity", type=Path, default=DATA / "mp3d" / "connectivity")
    parser.add_argument("--episodes", type=Path, default=DATA / "r2r" / "R2R_train.json")
    parser.add_argument("--objects", type=Path, default=None, help="REVERIE BBox folder")
    parser.add_argument("--regions", type=Path, default=None, help="room-label folder (procedural worlds)")
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--variants", nargs="+", default=[v[0] for v in VARIANTS],
                        choices=[v[0] for v in VARIANTS], metavar="LABEL",
                        help="the variants to time, by label (the first one is the ratios' base)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    scenes, episodes = Scenes(args.connectivity), load_episodes(args.episodes)
    sources = DataSources(objects=args.objects, regions=args.regions)
    rows, base = [], None
    for label, agent, overrides in [v for v in VARIANTS if v[0] in args.variants]:
        rate, params = train_rate(agent, overrides, args, scenes, episodes, sources)
        base = base or rate
        rows.append({"variant": label, "train_episodes_per_s": round(rate, 2),
                     "s_per_iteration": round(args.batch_size / rate, 3),
                     "vs_follower": round(rate / base, 3), "parameters": params})
        print(f"{label:>36}: {rate:7.2f} episodes/s ({rate / base:5.3f} x the follower), "
              f"{params / 1e6:5.1f}M parameters")
    print(json.dumps({"threads": args.threads, "batch_size": args.batch_size,
                      "sources": {k: str(v) for k, v in sources.to_dict().items() if v}, "rows": rows}))


if __name__ == "__main__":
    main()
