"""VIM-Net's ablation (Jia et al. 2022, Tables 3-4) and lambda sweep (Table 2) at one iteration budget.

Rows (RESULTS.md's shape), each on a procedural world's ``val_unseen`` houses and on real R2R
(``val_seen`` and ``heldout_train_scans``):

    follower     the EnvDrop-style follower (``vlnkit train follower``)
    +vmat        VIM-Net with V-mat only        (matchers stage, then joint)
    +tmat        VIM-Net with T-mat only        (matchers stage, then joint)
    +selftune    the follower's own weights inside VIM-Net with both matchers off and
                 self-tuning on (the step-back score is then the follower's softmax of the move)
    vmat+tmat    VIM-Net with both matchers, self-tuning off
    joint-only   (``--rows joint-only``) vmat+tmat trained jointly for all updates, no matchers stage
    vimnet       VIM-Net with both matchers and self-tuning (all), the step-back threshold picked
                 by SPL on the selection episodes among THRESHOLDS (0 = never step back)
    vimnet-thr0.3  the same with the config's default threshold 0.3, not tuned
    vimnet-lam0.4 ... vimnet-lam0.9   the ``vimnet`` checkpoint evaluated with another lambda

Budget: every trained row gets the same number of optimizer updates (``--iterations``, batch
``--batch-size``); a VIM-Net row spends ``--matcher-iterations`` of them on the matchers stage
(``--stage matchers``: the action scores are the matchers' alone, trained with the imitation
loss) and the rest on the joint stage (``--init-from`` the first). Every row is scored with its
run's *last* checkpoint (no checkpoint selection, so every row saw exactly the same number of
updates); the runs still validate every ``--eval-every`` iterations (procedural: ``val_seen``;
R2R: the first ``--select-episodes`` of ``val_seen``) for their logs. Self-tuning is off during
training (it acts only in greedy evaluation). ``wall_s`` is the training runs' time (config.json
to last checkpoint, validation included).

``heldout_train_scans``: the R2R train scans in :data:`HELDOUT_SCANS` (8 scans drawn once with
``numpy.random.default_rng(13)`` from the 61 sorted train scans) are removed from training;
their first ``--heldout-paths`` paths of ``R2R_train.json`` are the unseen set, and val_seen
episodes on those scans are dropped from ``val_seen``. The lambda sweep re-scores the ``vimnet``
checkpoint (trained with lambda 0.75) at each lambda; it does not retrain (the paper retrains).

Reproduce (one thread, while other jobs shared the 2 cores: per world about 45 minutes of training
- the follower 8, each VIM-Net row 12-15 - and 10-20 minutes of evaluation):

    . .venv/bin/activate
    python experiments/vimnet.py --data ../shared/data --out runs/vimnet

Finished runs in ``--out`` are not retrained; rows already in the results file are kept.
Timings were taken while other jobs shared the machine's 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import torch
from vimnet_plot import plot_backtrack

from vlnkit.agents.follower import FollowerConfig
from vlnkit.agents.vimnet import VimNet, VimNetConfig
from vlnkit.datasets import load_episodes
from vlnkit.datasets.r2r import write_r2r
from vlnkit.datasets.submission import write_submission
from vlnkit.evaluation import score_submission
from vlnkit.io import write_json
from vlnkit.scenes import Scenes
from vlnkit.training import checkpoint as ckpt
from vlnkit.training.agents import DataSources, builders_for, load_policy
from vlnkit.training.config import TrainConfig
from vlnkit.training.evaluate import greedy_trajectories, submission_of
from vlnkit.training.rollouts import make_env
from vlnkit.training.runs import run_train
from vlnkit.worlds.build import build_world
from vlnkit.worlds.config import WorldConfig

REPO = Path(__file__).resolve().parents[1]
KEYS = ("sr", "ne", "osr", "spl", "tl", "ndtw")
HELDOUT_SCANS = ("2n8kARJN3HM", "EDJbREhghzL", "i5noydFURQK", "kEZ7cmS4wCh", "mJXqzFtmKg4",
                 "sKLMLpTHeUy", "uNb9QFRL6hY", "ur6pFq6Qu1A")  # 710 train paths' scans; 45 val_seen paths
MODULES = {"+vmat": {"vmat": True, "tmat": False}, "+tmat": {"vmat": False, "tmat": True},
           "vmat+tmat": {"vmat": True, "tmat": True}}
LAMBDAS = (0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.9)
FULL_COMMAND = ("python experiments/vimnet.py --data ../shared/data --out runs/vimnet && "
                "python experiments/vimnet.py --data ../shared/data --out runs/vimnet --rows joint-only")
THRESHOLDS = (0.0, 0.05, 0.15, 0.3)  # step-back thresholds tried on the selection episodes (0: never)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--out", type=Path, default=REPO / "runs" / "vimnet")
    p.add_argument("--worlds", nargs="+", default=["procedural", "r2r"], choices=["procedural", "r2r"])
    p.add_argument("--iterations", type=int, default=300, help="optimizer updates per trained row")
    p.add_argument("--matcher-iterations", type=int, default=75, help="of them, the matchers stage's")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--eval-every", type=int, default=150)
    p.add_argument("--select-episodes", type=int, default=200)
    p.add_argument("--heldout-paths", type=int, default=100)
    p.add_argument("--max-steps", type=int, default=20, help="env steps per episode (room for step-backs)")
    p.add_argument("--rows", nargs="+", default=None, help="only these rows (default: all)")
    p.add_argument("--results", type=Path, default=REPO / "experiments" / "results" / "vimnet.json")
    return p.parse_args()


# ----------------------------------------------------------------------------- data


def procedural(args: argparse.Namespace) -> dict[str, Any]:
    """The procedural world (16 houses, seed 0, built once) and its files."""
    world = args.out / "world"
    if not (world / "world.json").is_file():
        build_world(WorldConfig(houses=16, seed=0, paths_per_house=60, features=False), world, log=print)
    return {"world": "procedural (houses 16, seed 0)", "connectivity": world / "connectivity",
            "train": world / "r2r" / "R2R_train.json", "select": world / "r2r" / "R2R_val_seen.json",
            "splits": {"val_unseen": world / "r2r" / "R2R_val_unseen.json"},
            "sources": DataSources(objects=world / "reverie" / "BBox", regions=world / "regions"),
            "select_episodes": 0, "max_steps": 0}


def real_r2r(args: argparse.Namespace) -> dict[str, Any]:
    """R2R train without the held-out scans, val_seen without them, and the held-out paths."""
    folder = args.out / "r2r_data"
    folder.mkdir(parents=True, exist_ok=True)
    train = load_episodes(args.data / "r2r" / "R2R_train.json")
    held = set(HELDOUT_SCANS)
    files = {"train": folder / "R2R_train_minus_heldout.json", "val_seen": folder / "R2R_val_seen_seen.json",
             "heldout_train_scans": folder / "R2R_train_heldout_scans.json"}
    if not all(f.is_file() for f in files.values()):
        write_r2r(files["train"], [e for e in train if e.scan not in held])
        val = load_episodes(args.data / "r2r" / "R2R_val_seen.json")
        write_r2r(files["val_seen"], [e for e in val if e.scan not in held])
        paths = sorted({e.path_id for e in train if e.scan in held})[: args.heldout_paths]
        keep = set(paths)
        write_r2r(files["heldout_train_scans"], [e for e in train if e.path_id in keep])
    return {"world": "r2r", "connectivity": args.data / "mp3d" / "connectivity", "train": files["train"],
            "select": files["val_seen"],
            "splits": {"val_seen": files["val_seen"], "heldout_train_scans": files["heldout_train_scans"]},
            "sources": DataSources(objects=args.data / "reverie" / "BBox"),
            "select_episodes": args.select_episodes, "max_steps": args.max_steps}


# ----------------------------------------------------------------------------- training


def train_config(args: argparse.Namespace, w: dict[str, Any], iterations: int, evaluate: bool,
                 init_from: str = "") -> TrainConfig:
    return TrainConfig(iterations=iterations, batch_size=args.batch_size, lr=1e-3, mode="teacher", seed=0,
                       eval_every=args.eval_every if evaluate else 0, eval_episodes=w["select_episodes"],
                       select_metric="spl", checkpoint_every=args.eval_every, progress_bar=False,
                       tensorboard=False, device="cpu", cpu_threads=1, max_steps=w["max_steps"],
                       init_from=init_from)


def done(run: Path, iterations: int) -> bool:
    latest = ckpt.latest_checkpoint(run / "checkpoints")
    return latest is not None and json.loads((latest / "trainer.json").read_text())["iteration"] >= iterations


def train(args: argparse.Namespace, w: dict[str, Any], name: str, root: Path) -> tuple[Path, float]:
    """Train row ``name``'s model (resuming); its final checkpoint and training seconds."""
    common = {"connectivity": w["connectivity"], "sources": w["sources"], "val_episodes": w["select"]}
    if name == "follower":
        run = root / "follower"
        if not done(run, args.iterations):
            run_train("follower", w["train"], run, config=train_config(args, w, args.iterations, True),
                      model=FollowerConfig(), **common)
        return final(run), span(run)
    if name == "joint-only":  # vmat+tmat without the matchers stage: all updates joint
        run = root / "joint-only"
        if not done(run, args.iterations):
            run_train("vimnet", w["train"], run, config=train_config(args, w, args.iterations, True),
                      model=VimNetConfig(stage="joint", self_tuning=False), **common)
        return final(run), span(run)
    switches = MODULES[name]
    first, second = root / f"{name}-matchers", root / f"{name}-joint"
    if not done(first, args.matcher_iterations):
        run_train("vimnet", w["train"], first, config=train_config(args, w, args.matcher_iterations, False),
                  model=VimNetConfig(stage="matchers", self_tuning=False, **switches), **common)
    rest = args.iterations - args.matcher_iterations
    if not done(second, rest):
        init = str(ckpt.latest_checkpoint(first / "checkpoints"))
        run_train("vimnet", w["train"], second, config=train_config(args, w, rest, True, init),
                  model=VimNetConfig(stage="joint", self_tuning=False, **switches), **common)
    return final(second), span(first) + span(second)


def final(run: Path) -> Path:
    """The run's last checkpoint: every row is scored after the same number of updates (no selection)."""
    latest = ckpt.latest_checkpoint(run / "checkpoints")
    if latest is None:
        raise RuntimeError(f"{run}: no checkpoint")
    return latest


def span(run: Path) -> float:
    """Seconds from the run's config.json to its last checkpoint (its training and validation time)."""
    return final(run).stat().st_mtime - (run / "config.json").stat().st_mtime


def command(args: argparse.Namespace, world: str, name: str) -> str:
    base = ("python experiments/vimnet.py --data " + shlex.quote(str(args.data)) + " --out "
            + shlex.quote(str(args.out)) + f" --worlds {world} --iterations {args.iterations} "
            f"--matcher-iterations {args.matcher_iterations} --batch-size {args.batch_size}")
    return f"{base} --rows {name}"


# ----------------------------------------------------------------------------- evaluation


def policy_for(name: str, checkpoints: dict[str, Path], lam: float = 0.75,
               threshold: float | None = None) -> torch.nn.Module:
    """The evaluated policy of row ``name`` (self-tuning, its threshold and lambda set here)."""
    model = _policy_for(name, checkpoints, lam)
    if threshold is not None:
        model.config = dataclasses.replace(model.config, backtrack_threshold=threshold,  # type: ignore[attr-defined]
                                           self_tuning=threshold > 0)
    return model


def tuned_threshold(name: str, checkpoints: dict[str, Path], w: dict[str, Any], root: Path
                    ) -> tuple[float, dict[str, float]]:
    """The step-back threshold of row ``name`` with the best SPL on the selection episodes (0: off)."""
    trial = {**w, "splits": {"select": w["select"]}}
    spl: dict[str, float] = {}
    for threshold in THRESHOLDS:
        model = policy_for(name, checkpoints, threshold=threshold)
        metrics, _ = evaluate(model, trial, "select", root / "select.json", w["select_episodes"])
        spl[str(threshold)] = metrics["spl"]
    return float(max(spl, key=lambda k: spl[k])), spl


def _policy_for(name: str, checkpoints: dict[str, Path], lam: float) -> torch.nn.Module:
    if name == "follower":
        return load_policy(checkpoints["follower"])[0]  # type: ignore[return-value]
    if name == "+selftune":  # the follower's weights; V-mat and T-mat off, so val is 0
        follower, _ = load_policy(checkpoints["follower"])
        fc = follower.config  # type: ignore[attr-defined]
        config = VimNetConfig(**{f.name: getattr(fc, f.name) for f in dataclasses.fields(FollowerConfig)},
                              vmat=False, tmat=False, self_tuning=True)
        model = VimNet(config)
        loaded = model.load_state_dict(follower.state_dict(), strict=False)  # type: ignore[attr-defined]
        extra = ("vmatcher.", "tmatcher.", "val_weight", "stop_bias")
        if loaded.unexpected_keys or not all(k.startswith(extra) for k in loaded.missing_keys):
            raise RuntimeError(f"follower weights do not fit VimNet: {loaded}")
        return model
    trained = "vmat+tmat" if name.startswith("vimnet") else name
    model, _ = load_policy(checkpoints[trained])  # joint-only: its own run
    tuned = name.startswith("vimnet")
    model.config = dataclasses.replace(model.config, self_tuning=tuned, lam=lam)  # type: ignore[attr-defined]
    return model  # type: ignore[return-value]


def evaluate(model: torch.nn.Module, w: dict[str, Any], split: str, out: Path, first: int = 0
             ) -> tuple[dict[str, float], list[Any]]:
    scenes = Scenes(w["connectivity"])
    episodes = load_episodes(w["splits"][split])
    episodes = episodes[:first] if first else episodes
    env = make_env(model, scenes, sorted({e.scan for e in episodes}), min(64, len(episodes)),  # type: ignore[arg-type]
                   max_steps=w["max_steps"], builders=builders_for(w["sources"]))
    records = greedy_trajectories(model, env, episodes, torch.device("cpu"))  # type: ignore[arg-type]
    write_submission(out, records)
    scores, summary = score_submission(submission_of(records), episodes, scenes, source=str(out))
    return {k: round(float(summary[k]), 4) for k in KEYS}, scores


def save(args: argparse.Namespace, rows: list[dict[str, Any]], extra: dict[str, Any]) -> None:
    """Write the results file (atomic), keeping the rows another world's process wrote meanwhile."""
    key = lambda r: (r["name"], r["split"], r["world"])  # noqa: E731
    mine = {key(r) for r in rows}
    on_disk = json.loads(args.results.read_text()) if args.results.is_file() else {}
    rows = [r for r in on_disk.get("rows", []) if key(r) not in mine] + rows
    extra = {**{k: on_disk[k] for k in ("backtrack_map",) if k in on_disk}, **extra}
    write_json(args.results, {
        "experiment": "vimnet",
        "command": FULL_COMMAND,
        "last_invocation": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "machine": {"python": platform.python_version(), "torch": torch.__version__, "threads": 1,
                    "device": "cpu", "note": "timings taken while other jobs shared the 2 cores"},
        "settings": {"iterations": args.iterations, "matcher_iterations": args.matcher_iterations,
                     "batch_size": args.batch_size, "eval_every": args.eval_every, "seed": 0,
                     "heldout_train_scans": list(HELDOUT_SCANS), "heldout_paths": args.heldout_paths,
                     "max_steps_r2r": args.max_steps},
        **extra, "rows": rows}, indent=1)
    write_markdown(args.results.with_suffix(".md"), rows)


ORDER = ("follower", "+vmat", "+tmat", "+selftune", "vmat+tmat", "joint-only", "vimnet", "vimnet-thr0.3")


def write_markdown(path: Path, rows: list[dict[str, Any]]) -> None:
    """The rows as a markdown table, by world, split and the ablation's order (the JSON is the source)."""
    rank = lambda r: (r["world"], r["split"], ORDER.index(r["name"]) if r["name"] in ORDER  # noqa: E731
                      else len(ORDER), r["name"])
    md = ["| row | world | split | SR | NE | OSR | SPL | TL | iterations |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=rank):
        m = r["metrics"]
        md.append(f"| {r['name']} | {r['world']} | {r['split']} | {m['sr']:.3f} | {m['ne']:.2f} | "
                  f"{m['osr']:.3f} | {m['spl']:.3f} | {m['tl']:.2f} | {r['budget']['iterations']} |")
    path.write_text("\n".join(md) + "\n")


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    old = json.loads(args.results.read_text()) if args.results.is_file() else {}
    rows: list[dict[str, Any]] = old.get("rows", [])
    extra: dict[str, Any] = {k: old[k] for k in ("backtrack_map",) if k in old}
    names = ["follower", "+vmat", "+tmat", "+selftune", "vmat+tmat", "vimnet", "vimnet-thr0.3",
             *[f"vimnet-lam{lam}" for lam in LAMBDAS if lam != 0.75]]
    for world in args.worlds:
        w = procedural(args) if world == "procedural" else real_r2r(args)
        root = args.out / world
        checkpoints: dict[str, Path] = {}
        walls: dict[str, float] = {}
        for name in ["follower", *MODULES, *(["joint-only"] if "joint-only" in (args.rows or []) else [])]:
            checkpoints[name], walls[name] = train(args, w, name, root)
        tuned: dict[str, tuple[float, dict[str, float]]] = {}
        for name in names if args.rows is None else args.rows:
            lam = float(name.removeprefix("vimnet-lam")) if "-lam" in name else 0.75
            threshold = None  # the trained config's (self-tuning as _policy_for sets it)
            if name in ("+selftune", "vimnet") or "-lam" in name:
                key = "+selftune" if name == "+selftune" else "vimnet"
                if key not in tuned:
                    tuned[key] = tuned_threshold(key, checkpoints, w, root)
                threshold = tuned[key][0]
            for split in w["splits"]:
                if "-lam" in name and split == "val_seen":
                    continue  # the sweep is on the unseen splits (the paper's is on test unseen)
                t0 = time.perf_counter()
                model = policy_for(name, checkpoints, lam, threshold)
                metrics, scores = evaluate(model, w, split, root / f"{name}_{split}.json")
                trained = "follower" if name in ("follower", "+selftune") else (
                    "vmat+tmat" if name.startswith("vimnet") else name)
                row = {"name": name, "split": split, "world": w["world"], "metrics": metrics,
                       "command": command(args, world, name),
                       "budget": {"iterations": args.iterations, "wall_s": round(walls[trained], 1),
                                  "eval_wall_s": round(time.perf_counter() - t0, 1)},
                       "notes": note(name, lam, tuned.get(name if name == "+selftune" else "vimnet"))}
                rows = [r for r in rows if (r["name"], r["split"], r["world"]) != (name, split, w["world"])]
                rows.append(row)
                if name in ("vimnet", "vimnet-thr0.3") and not extra.get("backtrack_map", {}).get("found"):
                    extra["backtrack_map"] = plot_backtrack(root, w, split, scores, REPO / "experiments"
                                                            / "results" / "vimnet_backtrack.png", name)
                save(args, rows, extra)
                print(json.dumps(row), flush=True)


def note(name: str, lam: float, tuned: tuple[float, dict[str, float]] | None) -> str:
    picked = "" if tuned is None else (f"; step-back threshold {tuned[0]} picked by SPL on the selection "
                                       f"episodes among {tuned[1]} (0 = never step back)")
    if name == "follower":
        return "the follower agent itself"
    if name == "+selftune":
        return ("the follower's weights inside VIM-Net, matchers off, self-tuning on (no extra training)"
                + picked)
    if name == "joint-only":
        return ("vmat+tmat trained jointly for all the updates (no matchers stage), self-tuning off: "
                "isolates the cost of spending updates on the matchers stage")
    if name == "vimnet-thr0.3":
        return "vmat+tmat checkpoint, self-tuning on with the config's default threshold 0.3 (not tuned)"
    if name.startswith("vimnet"):
        return f"vmat+tmat checkpoint, self-tuning, lambda {lam} at evaluation (trained with 0.75)" + picked
    return "self-tuning off"


if __name__ == "__main__":
    main()
