"""Objects on a procedural world's unseen houses: the follower vs the follower + OLC (+ aux tasks).

The procedural half of issue 10 (``objects_r2r.py`` is the real-R2R half). The world is the
``vlnkit demo`` one (16 houses, seed 0, 60 paths per house, no images; or ``--world``): its
renderer writes every view's object boxes (``reverie/BBox``) and every place's room type
(``regions/``). Every row trains the follower on the world's R2R_train with the same
iterations, batch, learning rate and seed (``WorldFollowerRecipe``'s: 1000 x 32 at 1e-3,
teacher forcing), through ``vlnkit.training.runs.run_train`` (what ``vlnkit train`` runs), picks
the checkpoint on val_seen by SPL, and scores it on val_seen and val_unseen (houses never trained
on). Every row sees the objects (pooled per view) and the room type of each place, as the
world follower does; the OLC rows add the per-object module. Unlike real R2R here, the room
labels exist, so ``follower+olc+aux`` has both auxiliary tasks of the thesis (object and room
classification, weight 0.1 each).

    . .venv/bin/activate
    python experiments/objects_world.py --out runs/objects_world
    python experiments/objects_world.py --out runs/objects_world --only follower+olc

Rows go to ``experiments/results/objects_world.json`` (+ ``.md``) after each one, and
``objects_world.png`` plots their SR. A finished run in ``--out`` is re-scored, not retrained.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import torch
from objects_plots import bar_png
from objects_r2r import METRICS, OLC, Row, _flag
from results_rows import LOAD_NOTE, machine_record

from vlnkit.agents.follower import FollowerConfig
from vlnkit.io import atomic_open, write_json
from vlnkit.training.agents import DataSources
from vlnkit.training.config import TrainConfig
from vlnkit.training.runs import run_eval, run_train

SPLITS = ("val_seen", "val_unseen")
ROWS = (
    Row("follower", {}, "pooled objects + room type per place, no OLC"),
    Row("follower+olc", {**OLC}, "OLC with summary, heading similarity and object attention"),
    Row("follower+olc@zero", {**OLC, "zero_init": True},
        "follower+olc with its object paths zero-initialised (objects.zero_init, objects_r2r's recipe)"),
    Row("follower+olc-summary", {**OLC, "summary": False}, "OLC without the object summary"),
    Row("follower+olc+aux", {**OLC, "object_weight": 0.1, "room_weight": 0.1},
        "OLC + object (mpcat40) and room classification, weight 0.1 each"),
)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=Path("runs/objects_world"))
    p.add_argument("--world", type=Path, default=None, help="an existing world (default: build the demo's)")
    p.add_argument("--results", type=Path,
                   default=Path(__file__).parent / "results" / "objects_world.json")
    p.add_argument("--iterations", type=int, default=1000)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", nargs="*", default=None, help="row names to run (others kept from the file)")
    return p.parse_args()


def world_dir(args: argparse.Namespace) -> Path:
    """The world to use: ``--world``, or the demo's world built once under ``--out``."""
    if args.world is not None:
        return Path(args.world)
    from vlnkit.worlds.build import build_world
    from vlnkit.worlds.config import WorldConfig

    world = args.out / "world"
    if not (world / "r2r" / "R2R_val_unseen.json").is_file():
        build_world(WorldConfig(houses=16, seed=0, paths_per_house=60, features=False), world, log=print)
    return world


def train_values(args: argparse.Namespace) -> dict[str, Any]:
    return {"iterations": args.iterations, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
            "mode": "teacher", "eval_every": 100, "checkpoint_every": 100, "select_metric": "spl",
            "device": "cpu", "cpu_threads": 1, "progress_bar": False, "tensorboard": False}


def run_row(row: Row, args: argparse.Namespace, world: Path) -> list[dict[str, Any]]:
    """Train (or resume) one row, evaluate its best val_seen checkpoint on both splits."""
    run, conn = args.out / row.name, world / "connectivity"
    sources = DataSources(objects=world / "reverie" / "BBox", regions=world / "regions")
    t0 = time.perf_counter()
    run_train("follower", world / "r2r" / "R2R_train.json", run,
              config=TrainConfig.from_dict(train_values(args)),
              model=FollowerConfig.from_dict({"objects": row.objects}), connectivity=conn,
              val_episodes=world / "r2r" / "R2R_val_seen.json", sources=sources)
    train_s = time.perf_counter() - t0
    best = (run / "checkpoint").resolve().name.split("_")[-1].lstrip("0")
    train = " ".join([f"vlnkit train follower --episodes {world}/r2r/R2R_train.json --val-episodes "
                      f"{world}/r2r/R2R_val_seen.json --connectivity {conn} --objects {world}/reverie/BBox "
                      f"--regions {world}/regions --out {run}"]
                     + [_flag(k, v) for k, v in train_values(args).items()]
                     + [_flag("objects_" + k, v) for k, v in row.objects.items()])
    out = []
    for split in SPLITS:
        scores = run_eval(run / "checkpoint", world / "r2r" / f"R2R_{split}.json",
                          run / f"{split}_submission.json", connectivity=conn, batch_size=64, device="cpu",
                          score=True)
        if scores is None:
            raise RuntimeError("run_eval(score=True) returned no scores")
        out.append({"name": row.name, "split": split, "world": "procedural (16 houses, seed 0)",
                    "metrics": {k: round(float(scores[k]), 4) for k in METRICS},
                    "command": f"{train} && vlnkit eval {run}/checkpoint --episodes "
                               f"{world}/r2r/R2R_{split}.json --connectivity {conn} --score",
                    "budget": {"iterations": args.iterations, "wall_s": round(train_s, 1)},
                    "notes": f"{row.notes}; seed {args.seed}; checkpoint of iteration {best} (best val_seen "
                             f"SPL); {int(scores['num_episodes'])} episodes"})
        print(json.dumps(out[-1]["metrics"] | {"row": row.name, "split": split}), flush=True)
    return out


def write_results(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    """The results JSON, its markdown table and the SR bar chart."""
    sr = {(r["name"], r["split"]): r["metrics"] for r in rows}
    names = list(dict.fromkeys(r["name"] for r in rows))
    gaps = {n: round(100 * (sr[(n, SPLITS[0])]["sr"] - sr[(n, SPLITS[1])]["sr"]), 1) for n in names
            if (n, SPLITS[0]) in sr and (n, SPLITS[1]) in sr}
    write_json(args.results, {
        "experiment": "objects_world",
        "command": f"python experiments/objects_world.py --out {args.out} --iterations {args.iterations}",
        "machine": machine_record(note=LOAD_NOTE),
        "settings": train_values(args) | {"world": "demo: 16 houses, seed 0, 60 paths per house, no images"},
        "seen_unseen_sr_gap_points": gaps, "rows": rows}, indent=1)
    lines = ["| row | val_seen SR | SPL | NE | val_unseen SR | SPL | NE | OSR | TL | SR gap (pts) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n in names:
        s, u = sr.get((n, SPLITS[0])), sr.get((n, SPLITS[1]))
        if s and u:
            lines.append(f"| {n} | {100 * s['sr']:.1f} | {100 * s['spl']:.1f} | {s['ne']:.2f} | "
                         f"{100 * u['sr']:.1f} | {100 * u['spl']:.1f} | {u['ne']:.2f} | "
                         f"{100 * u['osr']:.1f} | {u['tl']:.2f} | {gaps[n]:+.1f} |")
    with atomic_open(args.results.with_suffix(".md")) as f:
        f.write("# objects_world\n\n" + "\n".join(lines) + "\n")
    done = [n for n in names if n in gaps]
    if done:
        bar_png(args.results.with_name("objects_world.png"), done,
                {f"{split} SR": [sr[(n, split)]["sr"] for n in done] for split in SPLITS}, "SR",
                f"procedural world (16 houses): seen vs unseen houses, {args.iterations} iterations each")


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    world = world_dir(args)
    keep = args.only is not None and args.results.is_file()
    rows = json.loads(args.results.read_text())["rows"] if keep else []
    for row in ROWS:
        if args.only is not None and row.name not in args.only:
            continue
        rows = [r for r in rows if r["name"] != row.name] + run_row(row, args, world)
        order = [r.name for r in ROWS]
        rows.sort(key=lambda r: (order.index(r["name"]) if r["name"] in order else 99,
                                 SPLITS.index(r["split"])))
        write_results(args, rows)


if __name__ == "__main__":
    main()
