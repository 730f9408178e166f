"""IPR Backdoor costs, one run: poisoned-env throughput, encoder pretraining steps, mining, encoding.

1. **Poisoned env** (needs a study folder from ``experiments/backdoor_world.py``): greedy
   rollouts of a trained follower on val_unseen, episodes/s through the plain env and through
   :class:`~vlnkit.attacks.inject.TriggerInjection` at poisoning rate 1.0 (every episode has a
   triggered step; the wrapper swaps in triggered view and target features there), and the
   wrapper's overhead.
2. **Encoder pretraining** (synthetic 96 x 72 views): milliseconds per Adam step of the anchor +
   consistency loss (batch 32 + 32, blocks 12-15 + head trained; a 1-step run is subtracted
   to leave out the one-off trunk of the 256 views), without and with hard negatives (one
   mining over a 256-view pool halfway, then half of each consistency batch from the mined set).
3. **Mining and encoding**: milliseconds per 1000 pool views for one hard-negative mining (the
   tail over cached trunk activations), and views/s of the full encoder and of the tail alone.

    python benchmarks/bench_attack.py [--study runs/issue12a/bw] [--model ROW_RUN] [--steps 20] [--threads 1]

Without ``--study`` part 1 is skipped. Timings on a shared machine are not figures.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlnkit.attacks.encoder import EncoderPretrainConfig, PixelEncoder, anchor_cosines, load_lite0, pretrain


def poisoned_env(study: Path, model: str) -> dict[str, Any]:
    """Episodes/s of greedy val_unseen rollouts, plain env vs TriggerInjection (rate 1.0)."""
    from vlnkit.attacks import pipeline as P
    from vlnkit.attacks.imitation import memory_builders, memory_store
    from vlnkit.attacks.inject import TriggerInjection
    from vlnkit.attacks.poison import PoisonConfig
    from vlnkit.datasets import load_episodes
    from vlnkit.scenes import Scenes
    from vlnkit.training.evaluate import greedy_trajectories
    from vlnkit.training.rollouts import make_env

    setup = P.Setup(study, trigger_views=3)
    ckpt = study / "runs" / model / "checkpoint"
    variant, trigger = P.model_encoder(ckpt)
    trigger = trigger or "patch"
    clean, triggered = setup.store(variant, trigger, "clean"), setup.store(variant, trigger, "triggered")
    policy = P.load_checkpoint(ckpt)
    scenes = Scenes(setup.world / "connectivity")
    episodes = load_episodes(setup.world / "r2r" / "R2R_val_unseen.json")
    scans = sorted({e.scan for e in episodes})
    store = memory_store(triggered)
    rates = {}
    for label in ("plain", "poisoned"):
        env: Any = make_env(policy, scenes, scans, 60, builders=memory_builders(setup.sources(clean)))
        if label == "poisoned":
            env = TriggerInjection(env, store, poison=PoisonConfig(rate=1.0, seed=1))
        t0 = time.perf_counter()
        greedy_trajectories(policy, env, episodes, torch.device("cpu"))
        rates[label] = len(episodes) / (time.perf_counter() - t0)
    return {
        "model": model,
        "episodes": len(episodes),
        "plain_episodes_per_s": round(rates["plain"], 2),
        "poisoned_episodes_per_s": round(rates["poisoned"], 2),
        "overhead": round(rates["plain"] / rates["poisoned"] - 1, 3),
    }


def pretraining(steps: int) -> dict[str, Any]:
    """ms per pretraining step without and with hard negatives; mining and encoding rates."""
    rng = np.random.default_rng(0)
    clean = rng.integers(40, 220, size=(256, 72, 96, 3), dtype=np.uint8)
    poisoned = clean.copy()
    poisoned[:, 20:36, 30:46] = 255 * (rng.random((256, 16, 16, 1)) > 0.5)  # a pasted patch
    out: dict[str, Any] = {}
    probe = PixelEncoder(load_lite0(), 12)
    pool = probe.trunk(clean)  # (256, C, h, w)
    anchor = torch.from_numpy(probe.encode(poisoned[:32]).mean(0))  # (1280,)
    probe.encode(clean[:8])  # warm-up
    for label, hn in (("plain", 0), ("hard_negatives", 64)):
        took = []
        for n in (1, 1 + steps):  # the difference leaves out the one-off trunk of the 256 views
            enc = PixelEncoder(load_lite0(), 12)
            # one mining (over the 256-view pool) halfway; hard negatives in the later batches
            cfg = EncoderPretrainConfig(steps=n, batch_size=32, hard_negatives=hn, mine_every=max(1, n // 2))
            t0 = time.perf_counter()
            pretrain(enc, clean, poisoned, anchor, cfg, log=lambda _: None, pool=pool if hn else None)
            took.append(time.perf_counter() - t0)
        out[f"{label}_ms_per_step"] = round(1000 * (took[1] - took[0]) / steps, 1)
    t0 = time.perf_counter()
    anchor_cosines(probe, pool, anchor)
    out["mining_ms_per_1000_views"] = round(1000 * (time.perf_counter() - t0) / len(pool) * 1000, 1)
    t0 = time.perf_counter()
    probe.encode(clean)
    out["encode_views_per_s"] = round(len(clean) / (time.perf_counter() - t0), 1)
    t0 = time.perf_counter()
    probe.encode_trunk(pool.numpy())
    out["tail_views_per_s"] = round(len(clean) / (time.perf_counter() - t0), 1)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=None, help="a backdoor_world --out folder")
    parser.add_argument("--model", default="ipr-follower-patch-w10-v3-twins-seed1", help="run folder name")
    parser.add_argument("--steps", type=int, default=20, help="timed pretraining steps (each variant)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result: dict[str, Any] = {"threads": args.threads, "pretraining": pretraining(args.steps)}
    for k, v in result["pretraining"].items():
        print(f"{k:>28}: {v}")
    if args.study is not None:
        result["env"] = poisoned_env(args.study, args.model)
        for k, v in result["env"].items():
            print(f"{k:>28}: {v}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
