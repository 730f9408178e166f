"""Training throughput of the follower on R2R, side by side with the env alone, in one run.

Times teacher-forced imitation iterations (rollout + backward + optimizer step) of the
EnvDrop-style follower on real R2R training episodes: geometry-only, and with REVERIE object
features when ``--objects`` is given (and IL+RL with ``--rl``). Beside them it times the
teacher walking the same episodes through the env with no model, the simulator's share.
Prints episodes/s (median and mean iteration) and the projected time of one epoch of the
training file; ``--epoch`` also times one whole epoch of ``Trainer.fit`` end to end.

    python benchmarks/bench_train.py [--connectivity DIR] [--episodes R2R_train.json]
        [--objects reverie/BBox] [--iterations 10] [--batch-size 64] [--hidden-size 256] [--rl] [--epoch]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import torch

from vlnkit.agents import registry
from vlnkit.datasets import load_episodes
from vlnkit.envs import shortest_path_actions
from vlnkit.scenes import Scenes
from vlnkit.training.agents import DataSources, builders_for, fit_config
from vlnkit.training.checkpoint import seed_everything
from vlnkit.training.config import TrainConfig
from vlnkit.training.rollouts import make_env
from vlnkit.training.trainer import Trainer

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def env_only(policy: torch.nn.Module, scenes: Scenes, episodes: list, batch: int,
             sources: DataSources) -> float:
    """Episodes/s of the teacher walking the episodes through the env (observations built, no model)."""
    env = make_env(policy, scenes, sorted({e.scan for e in episodes}), batch,  # type: ignore[arg-type]
                   builders=builders_for(sources))
    env.reset(options={"episodes": episodes[:batch]})  # builds per-scan-set tables (objects) once
    t0 = time.perf_counter()
    for lo in range(0, len(episodes) - batch + 1, batch):
        obs, _ = env.reset(options={"episodes": episodes[lo : lo + batch]})
        while not obs["done"].all():
            obs, _, _, _, _ = env.step(shortest_path_actions(env))
    return (len(episodes) // batch * batch) / (time.perf_counter() - t0)


def train_rate(args: argparse.Namespace, scenes: Scenes, episodes: list, sources: DataSources,
               rl: bool) -> tuple[float, dict[str, float]]:
    """Episodes/s of follower training iterations: the median iteration after two warm-up ones.

    The median, not the mean, because this machine's two cores are shared with other work.
    """
    config_cls = registry.config_class("follower")
    model_config = fit_config(config_cls(hidden_size=args.hidden_size, value_head=rl), episodes, sources)
    seed_everything(0)
    policy = registry.make_policy("follower", model_config)
    config = TrainConfig(iterations=args.iterations + 2, batch_size=args.batch_size, progress_bar=False,
                         tensorboard=False, checkpoint_every=10_000, rl_weight=1.0 if rl else 0.0)
    times, stats = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, policy, scenes, episodes, Path(tmp) / "run", builders=builders_for(sources),
                          model_config=model_config.to_dict())
        for it in range(1, config.iterations + 1):
            t0 = time.perf_counter()
            stats = trainer.train_iteration(it)  # the loop body of Trainer.fit, without logging/checkpoints
            times.append(time.perf_counter() - t0)
        trainer.close()
    steady = times[2:]
    return args.batch_size / statistics.median(steady), {**stats, "mean_rate": args.batch_size * len(steady)
                                                         / sum(steady)}


def epoch_minutes(args: argparse.Namespace, scenes: Scenes, episodes: list) -> float:
    """Wall-clock minutes of ``Trainer.fit`` over one epoch (geometry IL), logs and checkpoint included."""
    model_config = fit_config(registry.config_class("follower")(hidden_size=args.hidden_size), episodes,
                              DataSources())
    seed_everything(0)
    policy = registry.make_policy("follower", model_config)
    iterations = -(-len(episodes) // args.batch_size)
    config = TrainConfig(iterations=iterations, batch_size=args.batch_size, progress_bar=False)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        trainer = Trainer(config, policy, scenes, episodes, Path(tmp) / "run",
                          model_config=model_config.to_dict())
        trainer.fit()
        trainer.close()
        return (time.perf_counter() - t0) / 60


def main() -> None:
    """Print env-only and training episodes/s and the projected epoch time."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connectivity", type=Path, default=DATA / "mp3d" / "connectivity")
    parser.add_argument("--episodes", type=Path, default=DATA / "r2r" / "R2R_train.json")
    parser.add_argument("--objects", type=Path, default=None, help="REVERIE BBox folder")
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--hidden-size", type=int, default=256)
    parser.add_argument("--rl", action="store_true", help="also time IL+RL (a second, sampled rollout)")
    parser.add_argument("--epoch", action="store_true", help="also time one whole epoch of Trainer.fit")
    args = parser.parse_args()
    scenes = Scenes(args.connectivity)
    episodes = load_episodes(args.episodes)
    probe = registry.make_policy("follower", fit_config(registry.config_class("follower")(), episodes[:500],
                                                        DataSources()))
    variants = [("geometry", DataSources(), False)]
    if args.objects is not None:
        variants.append(("geometry+objects", DataSources(objects=args.objects), False))
    if args.rl:
        variants.append(("geometry IL+RL", DataSources(), True))
    rows = []
    for label, sources, rl in variants:
        sim = env_only(probe, scenes, episodes[: 20 * args.batch_size], args.batch_size, sources)
        rate, stats = train_rate(args, scenes, episodes, sources, rl)
        rows.append({"variant": label, "env_only_episodes_per_s": round(sim, 1),
                     "train_episodes_per_s": round(rate, 1),
                     "mean_episodes_per_s": round(stats["mean_rate"], 1), "env_share": round(rate / sim, 3),
                     "epoch_minutes": round(len(episodes) / rate / 60, 2), "loss": round(stats["loss"], 3)})
        print(f"{label:>18}: env alone {sim:8.1f} ep/s | training {rate:6.1f} ep/s "
              f"(mean {stats['mean_rate']:6.1f}) "
              f"(env {100 * rate / sim:4.1f}% of the time) | epoch of {len(episodes)} episodes: "
              f"{len(episodes) / rate / 60:5.2f} min")
    summary: dict[str, object] = {"threads": torch.get_num_threads(), "batch_size": args.batch_size,
                                  "hidden_size": args.hidden_size, "rows": rows}
    if args.epoch:
        minutes = epoch_minutes(args, scenes, episodes)
        summary["measured_epoch_minutes"] = round(minutes, 2)
        print(f"one full epoch of Trainer.fit (geometry IL, {len(episodes)} episodes): {minutes:.2f} min")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
