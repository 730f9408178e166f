"""Follower vs transformer vs transformer + MLM/SAP pretraining, each trained to one compute budget.

Issue 9 asks for the follower, the cross-modal transformer without pretraining and the transformer
with MLM+SAP pretraining, each trained to a stated equal budget and scored with SR, SPL, NE, OSR,
nDTW (the keys ``vlnkit score`` prints, plus TL), on

    procedural   a procedural world's houses (the ``vlnkit demo`` world: 16 houses, seed 0, 60 paths
                 per house, no view features; objects + rooms observations, as
                 experiments/world_follower.py): trained on its train split, checkpoints picked on
                 val_seen, scored on val_unseen (unseen houses, used for nothing else; the world's
                 test split has no goals);
    real         real R2R with geometry + REVERIE objects (no images), the shared held-out split of
                 :func:`vlnkit.datasets.heldout.split_heldout`: trained on train minus the held-out
                 scans, checkpoints picked on the first --eval-episodes of val_seen minus them, scored
                 on all of that val_seen (seen houses; it overlaps the picking episodes) and on
                 ``heldout_train_scans`` (the held-out scans' train episodes: houses never trained on,
                 used for nothing else). The shared data has no R2R val_unseen.

Rows go to ``experiments/results/transformer_r2r.json`` in the shape of ``../shared/RESULTS.md``
(and a markdown table to ``transformer_r2r.md`` beside it), written atomically after every row.
Rows already in the file are skipped on a rerun (resume); ``--redo`` trains them again.

Reproduce (one CPU thread; about 25 minutes per world at the default budget on a loaded machine):

    . .venv/bin/activate
    python experiments/transformer_r2r.py --worlds procedural real --budget-s 300

Protocol (the same for every row of a world):

* Budget: ``--budget-s`` seconds of single-thread compute per row, enforced as iterations. Wall
  clock on a shared machine is unfair between rows run at different times, so each world first
  times an iteration of every phase side by side in this one process (the follower's training
  iteration, the transformer's, the transformer's MLM/SAP pretraining iteration: round-robin
  after ``--timing-warmup`` untimed iterations each, medians; the ratios hold under load even
  where the absolute seconds do not) and then gives every row ``budget_s / s_per_iteration``
  iterations. The timings are kept in the results file (``timing``) and reused on a rerun, so a
  resumed row keeps its iterations. Validation rollouts during training and the final scoring
  come on top of the budget (the same protocol for every row). ``transformer+pretrain`` spends
  ``--pretrain-share`` of its budget on MLM+SAP pretraining (equal task weights) on the same
  training episodes and the rest on fine-tuning from it (``--init-from``).
* Same batch size, seed, ``max_steps`` (15 panoramic moves; reference paths have 4-7 edges),
  teacher forcing, observation sources and selection (best val SPL checkpoint) for every row.
  Learning rates are each agent's own: follower 1e-3 (the procedural recipe's), transformer
  1e-4 (the library default; BERT-style models diverge at the follower's rate).
* The transformer is the library default (MiniLM-L6 text encoder, HAMT history, 4 x 256
  cross-modal layers) with the cheaper options of issue 9's speed work, the same for both
  transformer rows: ``--transformer-panorama keys`` (views attended to, not updated),
  ``--text-frozen-layers 4`` (MiniLM's embeddings and lowest 4 of 6 layers fixed, its top 2
  fine-tuned; HAMT fine-tunes all of its text encoder) and ``--precision bfloat16`` (autocast of
  the text encoder and cross-modal layers; weights and optimizer in float32). Together about
  1.6x cheaper per iteration than the default (benchmarks/bench_transformer.py).

A row whose run fails is recorded with its error and left out of the table; the next rows
still run. A run folder that already holds a run is resumed (a finished one is scored again).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import shlex
import statistics
import tempfile
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from results_rows import machine_record

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data"
RESULTS = REPO / "experiments" / "results" / "transformer_r2r.json"
WORLDS = ("procedural", "real")
ROWS = ("follower", "transformer", "transformer+pretrain")
PHASES = ("follower", "transformer", "pretrain")  # what one iteration of each row's phases is timed as
KEYS = ("sr", "spl", "ne", "osr", "tl", "ndtw")
MAX_STEPS = 15
LR = {"follower": 1e-3, "transformer": 1e-4}


@dataclass(frozen=True)
class World:
    """Where one world's episodes, graphs and observation files are, and which splits are scored."""

    name: str  # the results file's "world"
    train: Path
    select: Path  # validation episodes the best checkpoint is picked on
    scores: dict[str, Path]  # split name -> episodes the row is scored on
    connectivity: Path
    objects: Path
    regions: Path | None

    def sources(self) -> Any:
        from vlnkit.training.agents import DataSources

        return DataSources(objects=self.objects, regions=self.regions)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--worlds", nargs="+", default=list(WORLDS), choices=WORLDS)
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=ROWS)
    p.add_argument("--budget-s", type=float, default=300.0,
                   help="seconds of single-thread compute per row, as timed side by side (see the protocol)")
    p.add_argument("--seed", type=int, default=0, help="training seed of every row")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA,
                   help="folder with r2r/, mp3d/connectivity/ and reverie/BBox/ (default: %(default)s)")
    p.add_argument("--out", type=Path, default=REPO / "runs" / "transformer_r2r_budget",
                   help="root of the run folders (and of the procedural world and the R2R splits)")
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--batch-size", type=int, default=16, help="episodes per update, every row")
    p.add_argument("--pretrain-share", type=float, default=0.5,
                   help="share of transformer+pretrain's budget spent pretraining")
    p.add_argument("--transformer-panorama", choices=("tokens", "keys"), default="keys",
                   help="the transformer's panorama option, both transformer rows")
    p.add_argument("--text-frozen-layers", type=int, default=4,
                   help="the transformer's text_frozen_layers (MiniLM layers kept fixed), both rows")
    p.add_argument("--precision", choices=("float32", "bfloat16"), default="bfloat16",
                   help="the transformer's precision option, both transformer rows")
    p.add_argument("--evals", type=int, default=2, help="validation evaluations per training run")
    p.add_argument("--eval-episodes", type=int, default=200, help="validation episodes of those evaluations")
    p.add_argument("--timing-iterations", type=int, default=4, help="timed iterations of each phase")
    p.add_argument("--timing-warmup", type=int, default=2,
                   help="untimed iterations of each phase first (the first visit of a scan builds its object "
                        "table: R2R's 54 training scans need more than the procedural world's 16 houses)")
    p.add_argument("--timing-from", type=Path, default=None,
                   help="take the worlds' timings from this results file (another seed's: same iterations)")
    p.add_argument("--redo", action="store_true", help="train rows again that the results file holds")
    return p.parse_args()


def world_of(name: str, args: argparse.Namespace) -> World:
    """The procedural world (built under --out on first use) or real R2R's held-out split from --data."""
    if name == "real":
        d, files = args.data, r2r_split_files(args)
        return World("r2r", files["train"], files["val_seen"],
                     {"val_seen": files["val_seen"], "heldout_train_scans": files["heldout_train_scans"]},
                     d / "mp3d" / "connectivity", d / "reverie" / "BBox", None)
    from vlnkit.worlds.build import build_world, config_digest

    w = args.out / "world"
    built = w / "world.json"
    digest = config_digest(world_config())
    if not built.is_file() or json.loads(built.read_text()).get("config_digest") != digest:  # else built
        build_world(world_config(), w, progress=False, log=print)
    r = w / "r2r"
    return World("procedural", r / "R2R_train.json", r / "R2R_val_seen.json",
                 {"val_unseen": r / "R2R_val_unseen.json"},
                 w / "connectivity", w / "reverie" / "BBox", w / "regions")


def r2r_split_files(args: argparse.Namespace) -> dict[str, Path]:
    """R2R train minus the held-out scans, val_seen minus them, and their train episodes (R2R format)."""
    from vlnkit.datasets.heldout import write_heldout_files

    return write_heldout_files(args.data / "r2r", args.out / "splits")


def world_config() -> Any:
    from vlnkit.worlds.config import WorldConfig

    return WorldConfig(houses=16, seed=0, paths_per_house=60, features=False)


# ----------------------------------------------------------------- one phase's settings


def train_values(agent: str, args: argparse.Namespace, iterations: int, eval_every: int,
                 init_from: str = "") -> dict[str, Any]:
    """TrainConfig fields of a fine-tuning or training phase."""
    return {"iterations": iterations, "batch_size": args.batch_size, "seed": args.seed, "lr": LR[agent],
            "mode": "teacher", "max_steps": MAX_STEPS, "eval_every": eval_every,
            "eval_episodes": args.eval_episodes, "checkpoint_every": eval_every, "select_metric": "spl",
            "init_from": init_from, "device": "cpu", "cpu_threads": 1, "progress_bar": False,
            "tensorboard": False}


def pretrain_values(args: argparse.Namespace, iterations: int) -> dict[str, Any]:
    """PretrainConfig fields (MLM and SAP, equal weights, the library's lr)."""
    return {"iterations": iterations, "batch_size": args.batch_size, "seed": args.seed,
            "mlm_weight": 1.0, "sap_weight": 1.0, "itm_weight": 0.0, "max_steps": MAX_STEPS,
            "checkpoint_every": max(1, iterations // 2), "device": "cpu", "cpu_threads": 1,
            "progress_bar": False}


def model_values(agent: str, args: argparse.Namespace) -> dict[str, Any]:
    if agent != "transformer":
        return {}
    return {"panorama": args.transformer_panorama, "text_frozen_layers": args.text_frozen_layers,
            "precision": args.precision}


def model_config(agent: str, args: argparse.Namespace, world: World, init_from: str = "") -> Any:
    """The agent's config fitted to the world's training episodes and sources."""
    from vlnkit.agents import registry
    from vlnkit.datasets import load_episodes
    from vlnkit.training.agents import fit_config, inherit_vocabulary

    config = registry.config_class(agent).from_dict(model_values(agent, args))
    if init_from:
        config = inherit_vocabulary(config, init_from)
    return fit_config(config, load_episodes(world.train), world.sources())


# ----------------------------------------------------------------- the budget


def time_phases(args: argparse.Namespace, world: World) -> dict[str, float]:
    """Median seconds of one iteration of each phase, timed round-robin in this one process."""
    from vlnkit.agents.transformer import TransformerAgent
    from vlnkit.datasets import load_episodes
    from vlnkit.scenes import Scenes
    from vlnkit.training.agents import build_policy, builders_for
    from vlnkit.training.checkpoint import seed_everything
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.pretrain import PretrainConfig, Pretrainer
    from vlnkit.training.trainer import Trainer

    warm = args.timing_warmup
    n = args.timing_iterations + warm
    train, scenes = load_episodes(world.train), Scenes(world.connectivity)
    builders = builders_for(world.sources())
    times: dict[str, list[float]] = {phase: [] for phase in PHASES}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        steps = {}
        for phase in PHASES:
            agent = "follower" if phase == "follower" else "transformer"
            config = model_config(agent, args, world)
            seed_everything(args.seed)
            if phase == "pretrain":
                pconfig = PretrainConfig.from_dict({**pretrain_values(args, n), "checkpoint_every": 10**6})
                runner: Any = Pretrainer(pconfig, TransformerAgent(config), scenes, train,
                                         Path(tmp) / phase, builders=builders)
                steps[phase] = runner.update
            else:
                values = {**train_values(agent, args, n, 0), "eval_episodes": 0, "checkpoint_every": 10**6}
                runner = Trainer(TrainConfig.from_dict(values), build_policy(agent, config), scenes, train,
                                 Path(tmp) / phase, builders=builders, model_config=config.to_dict())
                steps[phase] = runner.train_iteration
            stack.callback(runner.close)
        for it in range(1, n + 1):  # round-robin: every phase sees the same load
            for phase in PHASES:
                t0 = time.perf_counter()
                steps[phase](it)
                times[phase].append(time.perf_counter() - t0)
    # the first iterations build the per-scan object tables
    return {**{phase: round(statistics.median(t[warm:]), 4) for phase, t in times.items()},
            "warmup": warm, "timed": args.timing_iterations}


def timing_of(args: argparse.Namespace, world: World) -> dict[str, float]:
    """The world's phase timings: from the results file when it has them (a rerun), else timed now."""
    with locked(args.results):
        stored = read_file(args).get("timing", {}).get(world.name)
    if args.timing_from is not None and not stored:
        stored = json.loads(args.timing_from.read_text())["timing"][world.name]
    if stored and not (args.redo and args.timing_from is None):
        if args.timing_from is not None:
            with locked(args.results):
                data = read_file(args) or new_file(args)
                data.setdefault("timing", {})[world.name] = stored
                write_file(args, data)
        return dict(stored)
    print(f"[{world.name}] timing one iteration of each phase side by side ...", flush=True)
    timing = time_phases(args, world)
    print(f"[{world.name}] s/iteration {timing}", flush=True)
    with locked(args.results):
        data = read_file(args) or new_file(args)
        data.setdefault("timing", {})[world.name] = timing
        write_file(args, data)
    return timing


def iterations_for(seconds: float, s_per_iteration: float, evals: int) -> tuple[int, int]:
    """(iterations, eval_every) that fill ``seconds``: a multiple of ``evals`` (at least ``evals``)."""
    every = max(1, int(seconds / s_per_iteration / evals))
    return every * evals, every


# ----------------------------------------------------------------- one row


def run_row(row: str, args: argparse.Namespace, world: World,
            timing: dict[str, float]) -> list[dict[str, Any]]:
    """Train (or resume) one row, score its best checkpoint on every scored split; one results row each."""
    from vlnkit.training.runs import run_eval

    slug = row.replace("+", "-")
    run_dir = args.out / world.name / slug
    agent = "follower" if row == "follower" else "transformer"
    base: dict[str, Any] = {"name": row, "world": world.name, "command": row_command(row, world, args)}
    t_row = time.perf_counter()
    try:
        phases: dict[str, Any] = {}
        init_from = ""
        if row == "transformer+pretrain":
            phases["pretrain"] = pretrain_phase(args, world, run_dir / "pretrain",
                                                args.budget_s * args.pretrain_share, timing["pretrain"])
            init_from = str(run_dir / "pretrain" / "checkpoint")
            train_dir, train_s = run_dir / "finetune", args.budget_s * (1 - args.pretrain_share)
        else:
            train_dir, train_s = run_dir, args.budget_s
        phases["train"] = train_phase(agent, args, world, train_dir, train_s, init_from, timing[agent])
        budget = {"budget_s": args.budget_s, "iterations": phases["train"]["iterations"],
                  "wall_s": round(sum(p["wall_s"] for p in phases.values()), 1), **phases}
        rows = []
        for split, episodes in world.scores.items():
            t0 = time.perf_counter()
            submission = train_dir / f"{split}_submission.json"
            summary = run_eval(train_dir / "checkpoint", episodes, submission,
                               connectivity=world.connectivity, batch_size=64, device="cpu", score=True,
                               log=lambda _: None)
            assert summary is not None  # score=True returns the official summary
            rows.append({**base, "split": split, "metrics": {k: round(float(summary[k]), 4) for k in KEYS},
                         "budget": {**budget, "score_wall_s": round(time.perf_counter() - t0, 1)},
                         "episodes": int(summary["num_episodes"]), "run_dir": str(train_dir),
                         "notes": notes(row, args, phases, split, world)})
    except Exception as err:  # one failing row must not stop the others
        tb = traceback.extract_tb(err.__traceback__)
        failed = {**base, "error": f"{type(err).__name__}: {err}",
                  "raised_at": f"{tb[-1].filename}:{tb[-1].lineno} ({tb[-1].name})",
                  "traceback": traceback.format_exc()}
        print(f"[{world.name}/{row}] FAILED: {failed['error']} at {failed['raised_at']}", flush=True)
        rows = [{**failed, "split": split} for split in world.scores]
    for r in rows:
        r["row_wall_s"] = round(time.perf_counter() - t_row, 1)
    return rows


def train_phase(agent: str, args: argparse.Namespace, world: World, run_dir: Path, seconds: float,
                init_from: str, s_per_iteration: float) -> dict[str, Any]:
    """Train ``agent`` for ``seconds`` of compute (as iterations) into ``run_dir``; the phase's record."""
    from vlnkit.datasets import load_episodes
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.runs import run_train

    iterations, every = iterations_for(seconds, s_per_iteration, args.evals)
    print(f"[{world.name}/{agent}] train {iterations} iterations ({s_per_iteration:.3f} s/it timed), "
          f"eval every {every}", flush=True)
    t0 = time.perf_counter()
    run_train(agent, world.train, run_dir, config=TrainConfig.from_dict(train_values(
        agent, args, iterations, every, init_from)),
        model=model_config(agent, args, world, init_from), connectivity=world.connectivity,
        val_episodes=world.select, sources=world.sources(), log=lambda _: None)
    curve = json.loads((run_dir / "curve.json").read_text())
    best = max(curve, key=lambda e: e["spl"])
    n_train = len(load_episodes(world.train))
    return {"iterations": iterations, "eval_every": every, "seconds": round(seconds, 1),
            "s_per_iteration": s_per_iteration, "wall_s": round(time.perf_counter() - t0, 1),
            "epochs": round(iterations * args.batch_size / n_train, 3),
            "best_iteration": int(best["iteration"]), "best_val_spl": round(float(best["spl"]), 4)}


def pretrain_phase(args: argparse.Namespace, world: World, run_dir: Path, seconds: float,
                   s_per_iteration: float) -> dict[str, Any]:
    """Pretrain the transformer (MLM + SAP) for ``seconds`` of compute into ``run_dir``; its record."""
    from vlnkit.training.pretrain import PretrainConfig, run_pretrain

    iterations, _ = iterations_for(seconds, s_per_iteration, 1)
    print(f"[{world.name}/pretrain] {iterations} iterations ({s_per_iteration:.3f} s/it timed)", flush=True)
    t0 = time.perf_counter()
    config = PretrainConfig.from_dict(pretrain_values(args, iterations))
    stats = run_pretrain(world.train, run_dir, config=config,
                         model=model_config("transformer", args, world), connectivity=world.connectivity,
                         sources=world.sources(), log=lambda _: None)
    return {"iterations": iterations, "seconds": round(seconds, 1), "s_per_iteration": s_per_iteration,
            "wall_s": round(time.perf_counter() - t0, 1),
            "last_stats": {k: round(float(v), 4) for k, v in stats.items()}}


def notes(row: str, args: argparse.Namespace, phases: dict[str, Any], split: str, world: World) -> str:
    t = phases["train"]
    text = (f"{t['iterations']} updates of batch {args.batch_size} ({t['epochs']} epochs; "
            f"{t['s_per_iteration']:.3f} s/it timed) in {t['wall_s']:.0f} s wall; best val SPL at iteration "
            f"{t['best_iteration']} of {t['iterations']}")
    if row == "transformer+pretrain":
        p = phases["pretrain"]
        text = (f"budget split {args.pretrain_share:.0%} pretraining / {1 - args.pretrain_share:.0%} "
                f"fine-tuning: {p['iterations']} MLM+SAP pretraining updates "
                f"({p['s_per_iteration']:.3f} s/it timed) in {p['wall_s']:.0f} s wall, then "
                + text + " of fine-tuning from it")
    if row != "follower":
        text += (f"; panorama {args.transformer_panorama}, text_frozen_layers {args.text_frozen_layers}, "
                 f"precision {args.precision}")
    picked = "val_seen minus the held-out scans" if world.name == "r2r" else "val_seen"
    text += f"; checkpoint picked on the first {args.eval_episodes} episodes of {picked}"
    if split == "heldout_train_scans":
        text += "; scored on the held-out scans' train episodes (never trained on, used for nothing else)"
    return text


def row_command(row: str, world: World, args: argparse.Namespace) -> str:
    """The command line that reruns this row alone (replacing it in the results file)."""
    key = "procedural" if world.name == "procedural" else "real"
    return (f"python experiments/transformer_r2r.py --worlds {key} --rows {shlex.quote(row)} --redo"
            + common_flags(args))


def common_flags(args: argparse.Namespace) -> str:
    flags = (f" --budget-s {args.budget_s:g} --seed {args.seed} --batch-size {args.batch_size}"
             f" --pretrain-share {args.pretrain_share:g} --transformer-panorama {args.transformer_panorama}"
             f" --text-frozen-layers {args.text_frozen_layers} --precision {args.precision}"
             f" --evals {args.evals} --eval-episodes {args.eval_episodes}"
             f" --timing-iterations {args.timing_iterations} --timing-warmup {args.timing_warmup}")
    if args.data != DEFAULT_DATA:
        flags += f" --data {shlex.quote(str(args.data))}"
    return flags


# ----------------------------------------------------------------- the results file


def settings(args: argparse.Namespace) -> dict[str, Any]:
    """What every row of the file shares (a file with other settings is refused)."""
    return {"budget_s_per_row": args.budget_s,
            "budget": "seconds of single-thread compute, enforced as iterations = budget_s / s_per_iteration "
                      "with each phase's s/iteration timed side by side in one process (file's timing)",
            "seed": args.seed, "batch_size": args.batch_size,
            "pretrain_share": args.pretrain_share, "pretrain_tasks": {"mlm": 1.0, "sap": 1.0},
            "transformer": {"panorama": args.transformer_panorama, "text_init": "minilm",
                            "text_frozen_layers": args.text_frozen_layers, "precision": args.precision,
                            "history": "hamt", "layers": 4, "hidden_size": 256},
            "lr": LR, "mode": "teacher", "max_steps": MAX_STEPS, "select_metric": "spl", "evals": args.evals,
            "eval_episodes": args.eval_episodes,
            "observations": {"procedural": "geometry + objects + rooms (no view features)",
                             "r2r": "geometry + REVERIE objects (no images)"},
            "r2r_split": "vlnkit.datasets.heldout.split_heldout: train, val_seen minus HELDOUT_TRAIN_SCANS",
            "procedural_world": world_config().to_dict() | {"generator": "defaults"},
            "data": str(args.data),
            "load": "timed and trained while other jobs shared the machine's 2 cores (6 jobs): absolute "
                    "seconds are not figures, the side-by-side ratios are"}


@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock for ``path`` (a file in the temp folder, not beside the results)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
    with open(Path(tempfile.gettempdir()) / f"transformer_r2r-{digest}.lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def read_file(args: argparse.Namespace) -> dict[str, Any]:
    """The results file ({} if absent); refuses a file with other settings."""
    if not args.results.is_file():
        return {}
    data = json.loads(args.results.read_text())
    if data.get("settings") != settings(args):
        raise SystemExit(f"{args.results} holds rows run with other settings; pass another --results")
    return dict(data)


def new_file(args: argparse.Namespace) -> dict[str, Any]:
    return {"experiment": "transformer_r2r",
            "command": "python experiments/transformer_r2r.py --worlds procedural real" + common_flags(args),
            "machine": machine_record(full_platform=True),
            "settings": settings(args), "timing": {}, "rows": []}


def write_file(args: argparse.Namespace, data: dict[str, Any]) -> None:
    """Write the results file atomically, and the markdown table beside it."""
    from vlnkit.io import write_json

    write_json(args.results, data, indent=1)
    tmp = args.results.with_suffix(".md.tmp")
    tmp.write_text(f"From `{args.results.name}` (budget {args.budget_s:g} s of single-thread compute per "
                   f"row, enforced as iterations; seed {args.seed}, batch {args.batch_size}; timed and "
                   f"trained under load, 6 jobs on 2 cores).\n\n{table(data['rows'])}\n")
    tmp.replace(args.results.with_suffix(".md"))


def write_rows(args: argparse.Namespace, new: list[dict[str, Any]]) -> None:
    """Add (or replace) one trained row's results rows in the results file, atomically."""
    with locked(args.results):
        data = read_file(args) or new_file(args)
        keys = {(r["name"], r["world"], r["split"]) for r in new}
        rows = [r for r in data["rows"] if (r["name"], r["world"], r["split"]) not in keys] + new
        order = [(w, sp, n) for w, splits in (("procedural", ("val_unseen",)),
                                              ("r2r", ("val_seen", "heldout_train_scans")))
                 for sp in splits for n in ROWS]
        data["rows"] = sorted(rows, key=lambda r: order.index((r["world"], r["split"], r["name"])))
        write_file(args, data)


def table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of the rows (rates in percent, distances in metres)."""
    lines = ["| world | split | row | SR | SPL | NE (m) | OSR | nDTW | updates | s/it timed | train wall s |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        head = f"| {r['world']} | {r['split']} | {r['name']} |"
        if "metrics" not in r:
            lines.append(head + f" failed: {r.get('error', '?')[:60]} | | | | | | | |")
            continue
        m, b = r["metrics"], r["budget"]
        updates, rate = str(b["train"]["iterations"]), f"{b['train']['s_per_iteration']:.3f}"
        if "pretrain" in b:
            updates = f"{b['pretrain']['iterations']} + {updates}"
            rate = f"{b['pretrain']['s_per_iteration']:.3f} / {rate}"
        cells = [f"{100 * m['sr']:.1f}", f"{100 * m['spl']:.1f}", f"{m['ne']:.2f}", f"{100 * m['osr']:.1f}",
                 f"{100 * m['ndtw']:.1f}", updates, rate, f"{b['wall_s']:.0f}"]
        lines.append(head + " " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)  # run_eval keeps torch's default; the trainers set cpu_threads themselves
    for name in args.worlds:
        world = world_of(name, args)
        with locked(args.results):
            done = {(r["name"], r["world"]) for r in read_file(args).get("rows", []) if "metrics" in r}
        todo = [row for row in args.rows if (row, world.name) not in done or args.redo]
        for row in sorted(set(args.rows) - set(todo)):
            print(f"[{world.name}/{row}] in {args.results} already; skipped (--redo trains it again)")
        if not todo:
            continue
        timing = timing_of(args, world)
        for row in todo:
            records = run_row(row, args, world, timing)
            write_rows(args, records)
            for record in records:
                brief = {k: v for k, v in record.items() if k not in ("traceback", "command")}
                print(json.dumps(brief), flush=True)
    print(f"\nwrote {args.results}")


if __name__ == "__main__":
    main()
