"""Real R2R without images: geometry-only vs geometry + REVERIE objects, Seq2Seq vs follower, IL vs IL+RL.

Issue 4 asks for val_seen SR/SPL/nDTW of agents trained on ``R2R_train.json`` with object
observations and no images. This script runs the 8-cell grid

    {seq2seq, follower} x {geometry, geometry+objects} x {IL, IL+RL}

through the library's own code path (``vlnkit.training.runs.run_train`` and ``run_eval``, the
calls ``vlnkit train`` / ``vlnkit eval`` make), one run folder per cell under ``--out``, and writes
``experiments/results/r2r_objects.json`` plus a markdown table on stdout.

Reproduce (one CPU core, about 90 minutes: 9 minutes of training per cell plus evaluation):

    . .venv/bin/activate
    python experiments/r2r_objects.py --data ../shared/data --out runs/r2r_objects

    # the exact same iteration counts as a previous results file (bit-identical runs):
    python experiments/r2r_objects.py --data ../shared/data --out runs/r2r_objects_again \
        --iterations-from experiments/results/r2r_objects.json

Protocol (the same for every cell):

* Observations: *geometry* = the heading/elevation encoding of views and candidates (plus the
  candidate distance) only; *geometry+objects* adds the pooled GloVe features of the REVERIE
  objects seen in each view (``--objects reverie/BBox``). No image features anywhere.
* IL = teacher forcing (``--mode teacher``); IL+RL = the same teacher-forced IL loss plus
  EnvDrop's A2C on a second, sampled rollout (``--rl-weight 1``; both agents get a critic
  with ``--value-head``). Teacher forcing beat student forcing (``--mode sample``) clearly at
  this budget in a 90 s pilot (follower val_seen[:300] SR 24% vs 10%; Seq2Seq 16% vs 0%).
* Budget: equal wall-clock training time per cell (``--cell-minutes``). Each cell first times a
  few iterations in a throwaway folder, then gets ``iterations = eval_every * --evals`` with
  ``eval_every`` chosen so that the run fits its minutes. So slower cells (RL, low-level
  Seq2Seq) see fewer episodes; the table reports epochs. ``--iterations-from`` skips the timing.
* max_steps: about twice the shortest-path teacher's longest episode on R2R_train (follower:
  7 panoramic moves -> 15; Seq2Seq: 35 low-level actions, p99 22 -> 40).
* Every ``eval_every`` iterations: greedy rollout on the first ``--eval-episodes`` (300) of
  val_seen, best checkpoint by SPL (``RUN/checkpoint``); that checkpoint is then rolled out on
  all of val_seen (``vlnkit eval``) and scored with the official scorer. (The shared data has
  no R2R val_unseen, so Anderson et al.'s val_unseen figure has nothing to compare with here.)
* seed 0, AdamW lr 5e-4, batch 64, hidden 256, torch on one thread.

A cell whose training fails is recorded with its error and traceback location; the other cells
still run. A cell whose run folder already holds a finished run is evaluated again, not retrained
(rerunning after a kill resumes an unfinished cell from its last checkpoint).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from results_rows import machine_record, with_rows

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
AGENTS = ("seq2seq", "follower")
OBSERVATIONS = ("geometry", "geometry+objects")
REGIMES = ("IL", "IL+RL")
MAX_STEPS = {"follower": 15, "seq2seq": 40}
ANDERSON_2018 = {"val_seen_sr": 0.386, "val_unseen_sr": 0.218}  # Seq2Seq with ResNet-152 features


@dataclass(frozen=True)
class Cell:
    """One run of the grid."""

    agent: str
    observations: str
    regime: str

    @property
    def name(self) -> str:
        return f"{self.agent}-{self.observations.replace('+', '-')}-{self.regime.replace('+', '-')}".lower()

    @property
    def objects(self) -> bool:
        return self.observations == "geometry+objects"

    @property
    def rl(self) -> bool:
        return self.regime == "IL+RL"


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=DEFAULT_DATA,
                   help="folder with r2r/, mp3d/connectivity/ and reverie/BBox/ (default: %(default)s)")
    p.add_argument("--out", type=Path, default=REPO / "runs" / "r2r_objects", help="root of the run folders")
    p.add_argument("--results", type=Path, default=REPO / "experiments" / "results" / "r2r_objects.json")
    p.add_argument("--cell-minutes", type=float, default=9.0, help="training wall time per cell")
    p.add_argument("--evals", type=int, default=12, help="validation evaluations per run")
    p.add_argument("--eval-episodes", type=int, default=300, help="val_seen episodes of those evaluations")
    p.add_argument("--timing-iterations", type=int, default=6, help="timed iterations (after 2 warm-up)")
    p.add_argument("--iterations-from", type=Path, default=None,
                   help="take each cell's iterations and eval_every from this results file (no timing)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--only", nargs="*", default=None,
                   help="run only these cell names (e.g. follower-geometry-il); the results file keeps "
                        "its other cells")
    return p.parse_args()


# ----------------------------------------------------------------- one cell's settings


def train_values(cell: Cell, args: argparse.Namespace, iterations: int, eval_every: int) -> dict[str, Any]:
    """TrainConfig fields of a cell (flat names; the CLI flag is the name with dashes)."""
    values: dict[str, Any] = {
        "iterations": iterations, "batch_size": args.batch_size, "seed": args.seed, "lr": args.lr,
        "mode": "teacher", "max_steps": MAX_STEPS[cell.agent],
        "eval_every": eval_every, "eval_episodes": args.eval_episodes, "checkpoint_every": eval_every,
        "select_metric": "spl", "device": "cpu", "cpu_threads": 1, "progress_bar": False,
    }
    if cell.rl:
        values["rl_weight"] = 1.0
    return values


def model_values(cell: Cell) -> dict[str, Any]:
    """Agent config fields of a cell (objects are switched on by passing --objects)."""
    return {"value_head": True} if cell.rl else {}  # A2C needs the critic


def paths(args: argparse.Namespace) -> dict[str, Path]:
    d = args.data
    return {"train": d / "r2r" / "R2R_train.json", "val": d / "r2r" / "R2R_val_seen.json",
            "connectivity": d / "mp3d" / "connectivity", "objects": d / "reverie" / "BBox"}


def _flag(name: str, value: Any) -> str:
    flag = "--" + name.replace("_", "-")
    if isinstance(value, bool):
        return flag if value else "--no-" + flag[2:]
    return f"{flag} {value}"


def cli_commands(cell: Cell, args: argparse.Namespace, run_dir: Path, tv: dict[str, Any]) -> str:
    """The equivalent ``vlnkit train`` + ``vlnkit eval`` command lines of a cell."""
    p = paths(args)
    train = ["vlnkit train", cell.agent, f"--episodes {p['train']}", f"--val-episodes {p['val']}",
             f"--connectivity {p['connectivity']}", f"--out {run_dir}"]
    if cell.objects:
        train.append(f"--objects {p['objects']}")
    train += [_flag(k, v) for k, v in tv.items()] + [_flag(k, v) for k, v in model_values(cell).items()]
    evaluate = (f"vlnkit eval {run_dir}/checkpoint --episodes {p['val']} --connectivity {p['connectivity']} "
                f"--out {run_dir}/val_seen_submission.json --device cpu --score")
    return " ".join(train) + " && " + evaluate


# ----------------------------------------------------------------- the budget


def seconds_per_iteration(cell: Cell, args: argparse.Namespace) -> float:
    """Median seconds of a training iteration of ``cell``, timed in a throwaway run folder."""
    from vlnkit.agents import registry
    from vlnkit.datasets import load_episodes
    from vlnkit.scenes import Scenes
    from vlnkit.training.agents import DataSources, build_policy, builders_for, fit_config
    from vlnkit.training.checkpoint import seed_everything
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.trainer import Trainer

    p = paths(args)
    train = load_episodes(p["train"])
    sources = DataSources(objects=p["objects"] if cell.objects else None)
    model_config = fit_config(registry.config_class(cell.agent).from_dict(model_values(cell)), train, sources)
    n = args.timing_iterations + 2
    values = {**train_values(cell, args, n, 0), "eval_episodes": 0, "checkpoint_every": 10**6,
              "tensorboard": False}
    seed_everything(args.seed)
    policy = build_policy(cell.agent, model_config)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(TrainConfig.from_dict(values), policy, Scenes(p["connectivity"]), train,
                          Path(tmp) / "run", builders=builders_for(sources),
                          model_config=model_config.to_dict())
        try:
            for it in range(1, n + 1):
                t0 = time.perf_counter()
                trainer.train_iteration(it)
                times.append(time.perf_counter() - t0)
        finally:
            trainer.close()
    steady = sorted(times[2:])  # the first iterations build the per-scan object tables
    return steady[len(steady) // 2]


def budget(cell: Cell, args: argparse.Namespace, previous: dict[str, dict[str, Any]],
           run_dir: Path) -> tuple[int, int, float | None]:
    """(iterations, eval_every, timed s/iteration or None) of a cell."""
    stored = run_dir / "config.json"
    if stored.is_file():  # resume / re-evaluate: the run's own settings
        train = json.loads(stored.read_text())["train"]
        return int(train["iterations"]), int(train["eval_every"]), None
    if cell.name in previous:
        rec = previous[cell.name]
        return int(rec["iterations"]), int(rec["eval_every"]), None
    try:
        sec = seconds_per_iteration(cell, args)
    except Exception as err:  # let run_train raise it again on the real code path, where it is recorded
        print(f"[{cell.name}] timing failed ({type(err).__name__}: {err}); running it anyway", flush=True)
        return args.evals, 1, None
    eval_every = max(1, math.floor(args.cell_minutes * 60 / sec / args.evals))
    return eval_every * args.evals, eval_every, sec


# ----------------------------------------------------------------- one cell


def best_iteration(run_dir: Path) -> int | None:
    link = run_dir / "checkpoint"
    if not link.exists():
        return None
    return int(link.resolve().name.split("_")[-1])


def run_cell(cell: Cell, args: argparse.Namespace, previous: dict[str, dict[str, Any]],
             n_train: int) -> dict[str, Any]:
    from vlnkit.agents import registry
    from vlnkit.training.agents import DataSources
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.runs import run_eval, run_train

    p = paths(args)
    run_dir = args.out / cell.name
    resumed = (run_dir / "config.json").is_file()
    record: dict[str, Any] = {"cell": cell.name, **asdict(cell), "run_dir": str(run_dir), "resumed": resumed}
    t_cell = time.perf_counter()
    try:
        iterations, eval_every, sec = budget(cell, args, previous, run_dir)
        tv = train_values(cell, args, iterations, eval_every)
        record.update(iterations=iterations, eval_every=eval_every,
                      epochs=round(iterations * args.batch_size / n_train, 2),
                      timed_s_per_iteration=None if sec is None else round(sec, 3),
                      max_steps=tv["max_steps"], command=cli_commands(cell, args, run_dir, tv))
        print(f"[{cell.name}] {iterations} iterations ({record['epochs']} epochs), eval every {eval_every}"
              + (f", {sec:.2f} s/it timed" if sec else ""), flush=True)
        t0 = time.perf_counter()
        run_train(cell.agent, p["train"], run_dir, config=TrainConfig.from_dict(tv),
                  model=registry.config_class(cell.agent).from_dict(model_values(cell)),
                  connectivity=p["connectivity"], val_episodes=p["val"],
                  sources=DataSources(objects=p["objects"] if cell.objects else None))
        record["train_wall_s"] = round(time.perf_counter() - t0, 1)
        record["best_iteration"] = best_iteration(run_dir)
        curve = json.loads((run_dir / "curve.json").read_text())
        best = max(curve, key=lambda e: e["spl"])
        record["val300_best"] = {k: round(best[k], 4) for k in ("iteration", "sr", "spl", "ndtw")}
        t0 = time.perf_counter()
        summary = run_eval(run_dir / "checkpoint", p["val"], run_dir / "val_seen_submission.json",
                           connectivity=p["connectivity"], batch_size=64, device="cpu", score=True)
        assert summary is not None  # score=True returns the official scores
        record["eval_wall_s"] = round(time.perf_counter() - t0, 1)
        (run_dir / "val_seen_scores.json").write_text(json.dumps(summary, indent=1))
        record.update(status="ok", **{k: round(float(summary[k]), 4)
                                      for k in ("sr", "spl", "ndtw", "ne", "osr", "tl", "num_episodes")})
    except Exception as err:  # a library bug in one cell must not stop the grid
        tb = traceback.extract_tb(err.__traceback__)
        record.update(status="failed", error=f"{type(err).__name__}: {err}",
                      raised_at=f"{tb[-1].filename}:{tb[-1].lineno} ({tb[-1].name})",
                      traceback=traceback.format_exc())
        print(f"[{cell.name}] FAILED: {record['error']} at {record['raised_at']}", flush=True)
    record["cell_wall_s"] = round(time.perf_counter() - t_cell, 1)
    return record


# ----------------------------------------------------------------- report


def pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def table(records: list[dict[str, Any]]) -> str:
    lines = ["| agent | observations | regime | iterations | epochs | train min | val_seen SR | SPL | nDTW |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in records:
        head = f"| {r['agent']} | {r['observations']} | {r['regime']} | {r.get('iterations', '-')} | "
        if r.get("status") != "ok":
            lines.append(head + f"{r.get('epochs', '-')} | - | failed: {r['error'][:70]} | | |")
            continue
        scores = " | ".join(pct(r[k]) for k in ("sr", "spl", "ndtw"))
        lines.append(head + f"{r['epochs']} | {r['train_wall_s'] / 60:.1f} | {scores} |")
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)  # run_eval keeps torch's default; the trainer sets cpu_threads itself
    from vlnkit.datasets import load_episodes

    n_train = len(load_episodes(paths(args)["train"]))
    previous: dict[str, dict[str, Any]] = {}
    if args.iterations_from is not None:
        previous = {r["cell"]: r for r in json.loads(args.iterations_from.read_text())["cells"]
                    if "iterations" in r}
    cells = [Cell(a, o, r) for a in AGENTS for o in OBSERVATIONS for r in REGIMES]
    if args.only:
        cells = [c for c in cells if c.name in args.only]
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = []
    for cell in cells:
        records.append(run_cell(cell, args, previous, n_train))
        brief = {k: v for k, v in records[-1].items() if k not in ("traceback", "command")}
        print(json.dumps(brief), flush=True)
        write_results(args, records, round(time.perf_counter() - t0, 1), n_train)  # kept if killed
    print(f"\nwrote {args.results} (grid wall time {(time.perf_counter() - t0) / 60:.1f} min)\n")
    print(table(records))


def write_results(args: argparse.Namespace, records: list[dict[str, Any]], grid_s: float,
                  n_train: int) -> None:
    """The results file (atomically), with the settings and the cells run so far.

    With ``--only``, the file's other cells are kept (in grid order).
    """
    from vlnkit.io import write_json

    if args.only and args.results.is_file():
        ran = {r["cell"] for r in records}
        kept = [r for r in json.loads(args.results.read_text())["cells"] if r["cell"] not in ran]
        order = [Cell(a, o, r).name for a in AGENTS for o in OBSERVATIONS for r in REGIMES]
        records = sorted([*kept, *records], key=lambda r: order.index(r["cell"]))

    out: dict[str, Any] = {
        "command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "grid_wall_s": grid_s,
        "settings": {"cell_minutes": args.cell_minutes, "evals": args.evals,
                     "eval_episodes": args.eval_episodes,
                     "seed": args.seed, "lr": args.lr, "batch_size": args.batch_size, "mode": "teacher",
                     "rl_weight_il_rl": 1.0, "optimizer": "adamw", "hidden_size": 256, "select_metric": "spl",
                     "max_steps": MAX_STEPS, "train_episodes": n_train, "data": str(args.data)},
        "machine": machine_record(full_platform=True),
        "reference_anderson_2018_resnet": ANDERSON_2018,
        "cells": records,
    }
    write_json(args.results, with_rows(args.results.stem, out), indent=1)


if __name__ == "__main__":
    main()
