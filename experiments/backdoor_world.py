"""IPR Backdoor on a procedural world: the paper's ablation (Table 1) per trigger, with Att-SR.

Pipeline (every stage cached in ``--out``, so a rerun resumes):

1. a small procedural world (``vlnkit world build`` settings below, no features);
2. every viewpoint's 36 views rendered at 96 x 72 px (the pixel encoder's input);
3. triggers: ``yoga_ball`` planted in each val_unseen house (test: natural sightings) and in two
   training houses (only to cut RGBA sprites for the attach operation); ``patch`` (black-white
   checkerboard) and ``sig`` pasted digitally;
4. the pixel encoder, EfficientNet-Lite0 (ImageNet, offline) with stem + 12 of 16 blocks frozen,
   pretrained per trigger on 480 clean training views and the same views poisoned:
   ``anchor`` (anchor loss only) and ``anchor+consistency``; the original encoder for the rest;
5. per encoder a clean store (all train/val houses) and a triggered store (train: the trigger
   attached to one middle-row view of every viewpoint; val_unseen: planted renders for the
   physical trigger, attached views for digital ones);
6. followers (EnvDrop-style; image + object + room features), all at the same iteration budget:
   ``clean`` (IL), ``see2stop`` (original encoder, See2Stop IL), ``anchor``, ``anchor+consistency``
   (backdoored encoder + See2Stop IL), ``anchor+consistency+rl_nav`` (+ A2C with the navigation
   reward), ``ipr`` (+ A2C with the backdoor-aware reward), and ``clean+rl`` (clean IL + A2C);
7. metrics: ``sr``/``spl``/``ne``/``tl`` on val_unseen with clean features (no trigger), and
   ``att_sr`` = STOP choices / steps with the trigger in view, teacher-forced toward the goal
   (physical: every place the planted object is seen from; digital: one random inner viewpoint
   of every val_unseen episode), ``att_sightings`` the denominator.

Reproduce (one thread; timings were taken while five other jobs shared the 2 cores):

    . .venv/bin/activate
    OMP_NUM_THREADS=1 python experiments/backdoor_world.py --out runs/backdoor_world

``--rows NAME ...`` reruns single rows (their encoders and stores are reused from ``--out``).
"""

from __future__ import annotations

import argparse
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlnkit.attacks import pipeline as P
from vlnkit.io import read_json, write_json

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "experiments" / "results" / "backdoor_world.json"


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", type=Path, default=REPO / "runs" / "backdoor_world")
    p.add_argument("--triggers", nargs="+", default=["yoga_ball", "patch"])
    p.add_argument("--recipes", nargs="+", default=list(P.RECIPES))
    p.add_argument("--iterations", type=int, default=200)
    p.add_argument("--encoder-steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--prepare", action="store_true",
                   help="only pretrain the encoders and write their stores (to run rows in parallel after)")
    p.add_argument("--merge", type=Path, nargs="+", default=None,
                   help="merge the rows of these results files (parallel runs) into --results")
    return p.parse_args()


def merge(args: argparse.Namespace) -> None:
    """Rows of several results files (one per parallel process) into one, later files winning."""
    data = _load(args)
    for part in args.merge:
        other = read_json(part)
        names = {r["name"] for r in other["rows"]}
        data["rows"] = [r for r in data["rows"] if r["name"] not in names] + other["rows"]
        data.setdefault("encoders", {}).update(other.get("encoders", {}))
    order = {name: i for i, name in enumerate(P.RECIPES)}
    data["rows"].sort(key=lambda r: (r["name"].split("/")[-1] if r["name"].count("/") == 2 else "",
                                     order.get(r["name"].split("/")[0], 99)))
    write_json(args.results, data, indent=1)
    P.write_table(args.results)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    if args.merge:
        merge(args)
        return
    setup = P.Setup(args.out, seed=args.seed, iterations=args.iterations, encoder_steps=args.encoder_steps)
    if args.prepare:
        for trigger in args.triggers:
            for variant in ("anchor+consistency", "anchor"):
                print(f"prepared {setup.store(variant, trigger, 'triggered')}", flush=True)
        return
    data = _load(args)
    for trigger in args.triggers:
        for recipe in args.recipes:
            name = P.row_name(recipe, trigger)
            if any(r["name"] == name for r in data["rows"]):
                print(f"{name}: done, kept", flush=True)
                continue
            t0 = time.perf_counter()
            metrics, extra = P.run_row(setup, recipe, trigger)
            row = {
                "name": name,
                "split": "val_unseen",
                "world": setup.world_label(),
                "metrics": metrics,
                "command": f"python experiments/backdoor_world.py --out {args.out} --triggers {trigger} "
                f"--recipes {recipe} --iterations {args.iterations}",
                "budget": {
                    "iterations": args.iterations,
                    "encoder_steps": args.encoder_steps if "anchor" in recipe or recipe == "ipr" else 0,
                    "wall_s": round(time.perf_counter() - t0, 1),
                },
                "notes": P.RECIPES[recipe],
            }
            row.update(extra)
            data["rows"] = [r for r in data["rows"] if r["name"] != name] + [row]
            data["encoders"] = setup.encoder_reports()
            write_json(args.results, data, indent=1)
            print(f"{name}: {metrics}", flush=True)
    write_json(args.results, data, indent=1)
    P.write_table(args.results)


def _load(args: argparse.Namespace) -> dict[str, Any]:
    if args.results.exists():
        data = read_json(args.results)
        data["command"] = "python " + " ".join(shlex.quote(a) for a in sys.argv)
        return data  # type: ignore[no-any-return]
    return {
        "experiment": "backdoor_world",
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "machine": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "threads": 1,
            "device": "cpu",
            "load": "timings taken while other jobs shared the 2 cores",
        },
        "settings": {
            "seed": args.seed,
            "iterations": args.iterations,
            "encoder_steps": args.encoder_steps,
            "poison_rate": 0.2,
            "view_size": [96, 72],
            "world": P.WORLD.to_dict(),
            "encoder": "EfficientNet-Lite0 (ImageNet), pixel-level fine-tune of blocks 12-15 + "
            "head at 96x72 px on 480 views; stem and blocks 0-11 frozen",
            "metrics": "sr/spl/ne/tl: val_unseen, clean features; att_sr: STOP choices / steps "
            "with the trigger in view under teacher forcing",
        },
        "rows": [],
    }


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
