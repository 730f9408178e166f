"""VIM-Net's ablation (Jia et al. 2022, Tables 3-4) and lambda sweep (Table 2) at one iteration budget.

Rows (RESULTS.md's shape), each on a procedural world's ``val_unseen`` houses and on real R2R
(``val_seen`` and ``heldout_train_scans``):

    follower     the EnvDrop-style follower (``vlnkit train follower``)
    +vmat        VIM-Net with V-mat only, trained jointly from the start, self-tuning off
    +tmat        VIM-Net with T-mat only, likewise
    +selftune    the follower's own weights inside VIM-Net with both matchers off and
                 self-tuning on (the match-based signals then read the follower's probabilities)
    vmat+tmat    VIM-Net with both matchers, self-tuning off
    vimnet       VIM-Net with both matchers and self-tuning (all); the step-back threshold is
                 picked by SPL on the selection episodes among THRESHOLDS[--signal] (0: off)
    vimnet-lam0.4 ... vimnet-lam0.9   the ``vimnet`` checkpoint evaluated with another lambda
    <module>-pretrain  (``--rows``, not by default) the old recipe: ``--matcher-iterations`` of
                 the updates on the matchers stage (``--stage matchers``: the action scores are
                 the matchers' alone, trained with the imitation loss), then joint (``--init-from``)

Budget: every trained row gets the same number of optimizer updates (``--iterations``, batch
``--batch-size``). Every row is scored with its run's *last* checkpoint (no checkpoint
selection); the runs still validate every ``--eval-every`` iterations (procedural: ``val_seen``;
R2R: the first ``--select-episodes`` of ``val_seen``) for their logs. Self-tuning is off during
training (it acts only in greedy evaluation). ``wall_s`` is the training runs' time (config.json
to last checkpoint, validation included). ``--seed s`` (s > 0) trains new runs and names the
rows ``NAME-seeds``.

``heldout_train_scans``: the project's shared split, :func:`vlnkit.datasets.heldout.split_heldout`
(the 7 scans of ``HELDOUT_TRAIN_SCANS``): R2R train minus those scans is trained on, val_seen minus
them stays seen, and all 1,714 train episodes on them are the unseen set.

``--measure-signal`` first records, with the vmat+tmat checkpoint on the selection episodes, every
self-tuning signal's score of each move taken and whether the move was off-path (did not bring
the agent closer to the goal), and stores each signal's AUC and precision/recall under
``signal`` in the results file (:mod:`vlnkit.agents.vimnet.signals`).

The lambda sweep re-scores the ``vimnet`` checkpoint (trained with lambda 0.75) at each lambda:
lambda is an evaluation-time weight here; the paper's Table 2 trains one model per lambda.

Reproduce (one thread; the top-level ``command`` of the results file is the whole sequence):

    . .venv/bin/activate
    python experiments/vimnet.py --data ../shared/data --out runs/vimnet --measure-signal

Finished runs in ``--out`` are not retrained; rows already in the results file are kept.
Timings were taken while other jobs shared the machine's 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from results_rows import LOAD_NOTE, machine_record
from vimnet_plot import plot_backtrack

from vlnkit.agents.follower import FollowerConfig
from vlnkit.agents.vimnet import VimNet, VimNetConfig
from vlnkit.agents.vimnet.signals import SIGNALS, GoalOracle, record_moves, signal_quality
from vlnkit.datasets import load_episodes
from vlnkit.datasets.heldout import HELDOUT_TRAIN_SCANS, split_heldout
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
MODULES: dict[str, dict[str, Any]] = {"+vmat": {"vmat": True, "tmat": False},
                                      "+tmat": {"vmat": False, "tmat": True},
                                      "vmat+tmat": {"vmat": True, "tmat": True}}
# Run folders of the models trained before the recipe changed (procedural world, seed 0), kept.
RUN_DIRS = {"vmat+tmat": "joint-only", "+vmat": "+vmat-jointonly", "+tmat": "+tmat-jointonly",
            "+vmat-pretrain": "+vmat", "+tmat-pretrain": "+tmat", "vmat+tmat-pretrain": "vmat+tmat"}
LAMBDAS = (0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.9)
ROWS = ("follower", "+vmat", "+tmat", "+selftune", "vmat+tmat", "vimnet",
        *[f"vimnet-lam{lam}" for lam in LAMBDAS if lam != 0.75])
PRETRAIN_ROWS = ("+vmat-pretrain", "+tmat-pretrain", "vmat+tmat-pretrain")  # the old recipe, on request
FIXED_ROWS = ("vimnet-thr0.3", "vimnet-thr0.4")  # vimnet with an untuned step-back threshold (for the map)
ORACLE = "vimnet-oracle"  # diagnostic: self-tuning after exactly the off-path moves (signals.GoalOracle)
FULL_COMMAND = ("python experiments/vimnet.py --data ../shared/data --out runs/vimnet --measure-signal && "
                "python experiments/vimnet.py --data ../shared/data --out runs/vimnet --worlds procedural "
                "--seed 1 --rows follower vmat+tmat vimnet")
# Step-back thresholds tried on the selection episodes, per signal (0: never step back).
THRESHOLDS = {"val": (0.0, 0.05, 0.15, 0.3), "margin": (0.0, 0.3, 0.4, 0.45), "prob": (0.0, 0.3, 0.4, 0.5)}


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
    p.add_argument("--seed", type=int, default=0, help="training seed (a seed s > 0 names rows NAME-seeds)")
    p.add_argument("--max-steps", type=int, default=20, help="env steps per episode (room for step-backs)")
    p.add_argument("--rows", nargs="+", default=None, choices=[*ROWS, *PRETRAIN_ROWS, *FIXED_ROWS, ORACLE],
                   help="only these rows (default: all but the -pretrain ones)")
    p.add_argument("--signal", default="auto", choices=["auto", *SIGNALS],
                   help="self-tuning's step-back signal; auto: the one of best AUC measured on the world")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), default=None,
                   help="only compare rows A and B from their saved submissions: paired SR/SPL difference "
                        "B - A with a bootstrap 95%% interval per split (no model is run)")
    p.add_argument("--measure-signal", action="store_true",
                   help="first record every signal's precision at predicting off-path moves")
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
    """The shared held-out split (:mod:`vlnkit.datasets.heldout`): train, val_seen and heldout files."""
    folder = args.out / "r2r_split"
    folder.mkdir(parents=True, exist_ok=True)
    files = {"train": folder / "R2R_train_minus_heldout.json", "val_seen": folder / "R2R_val_seen_seen.json",
             "heldout_train_scans": folder / "R2R_train_heldout_scans.json"}
    if not all(f.is_file() for f in files.values()):
        load = lambda name: json.loads((args.data / "r2r" / name).read_text())  # noqa: E731
        split = split_heldout(load("R2R_train.json"), load("R2R_val_seen.json"))
        for key, records in (("train", split.train), ("val_seen", split.val_seen),
                             ("heldout_train_scans", split.heldout)):
            write_json(files[key], records)
    return {"world": "r2r", "connectivity": args.data / "mp3d" / "connectivity", "train": files["train"],
            "select": files["val_seen"],
            "splits": {"val_seen": files["val_seen"], "heldout_train_scans": files["heldout_train_scans"]},
            "sources": DataSources(objects=args.data / "reverie" / "BBox"),
            "select_episodes": args.select_episodes, "max_steps": args.max_steps}


# ----------------------------------------------------------------------------- training


def train_config(args: argparse.Namespace, w: dict[str, Any], iterations: int, evaluate: bool,
                 init_from: str = "") -> TrainConfig:
    return TrainConfig(iterations=iterations, batch_size=args.batch_size, lr=1e-3, mode="teacher",
                       seed=args.seed, eval_every=args.eval_every if evaluate else 0,
                       eval_episodes=w["select_episodes"], select_metric="spl",
                       checkpoint_every=args.eval_every, progress_bar=False, tensorboard=False, device="cpu",
                       cpu_threads=1, max_steps=w["max_steps"], init_from=init_from)


def done(run: Path, iterations: int) -> bool:
    latest = ckpt.latest_checkpoint(run / "checkpoints")
    return latest is not None and json.loads((latest / "trainer.json").read_text())["iteration"] >= iterations


def run_dir(root: Path, model: str, seed: int) -> Path:
    """Where model ``model``'s run lives (the names of the runs made before the seed option kept)."""
    name = RUN_DIRS.get(model, model)
    return root / (name if seed == 0 else f"{name}-s{seed}")


def train(args: argparse.Namespace, w: dict[str, Any], model: str, root: Path) -> tuple[Path, float]:
    """Train ``model`` (resuming): its final checkpoint and training seconds.

    ``follower``; ``+vmat``/``+tmat``/``vmat+tmat`` trained jointly for all the updates (the
    default recipe); ``<module>-pretrain``: the matchers stage first, then joint (the old recipe).
    """
    common = {"connectivity": w["connectivity"], "sources": w["sources"], "val_episodes": w["select"]}
    run = run_dir(root, model, args.seed)
    if model == "follower":
        if not done(run, args.iterations):
            run_train("follower", w["train"], run, config=train_config(args, w, args.iterations, True),
                      model=FollowerConfig(), **common)
        return final(run), span(run)
    if model in MODULES:
        if not done(run, args.iterations):
            run_train("vimnet", w["train"], run, config=train_config(args, w, args.iterations, True),
                      model=VimNetConfig(stage="joint", self_tuning=False, **MODULES[model]), **common)
        return final(run), span(run)
    switches = MODULES[model.removesuffix("-pretrain")]
    first, second = run.with_name(run.name + "-matchers"), run.with_name(run.name + "-joint")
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
            f"--batch-size {args.batch_size}")
    tuning = f" --signal {args.signal}" if name == "+selftune" or name.startswith("vimnet") else ""
    seed = f" --seed {args.seed}" if args.seed else ""
    pretrain = f" --matcher-iterations {args.matcher_iterations}" if name.endswith("-pretrain") else ""
    return f"{base}{tuning}{seed}{pretrain} --rows {name}"


def model_of(row: str) -> str:
    """The trained model a row evaluates."""
    if row in ("follower", "+selftune"):
        return "follower"
    return "vmat+tmat" if row.startswith("vimnet") else row


# ----------------------------------------------------------------------------- evaluation


def policy_for(row: str, checkpoint: Path, signal: str, lam: float = 0.75, threshold: float = 0.0
               ) -> torch.nn.Module:
    """Row ``row``'s policy: self-tuning on with ``signal`` where ``threshold`` > 0, lambda ``lam``."""
    if row == "+selftune":  # the follower's weights; V-mat and T-mat off, so val is 0
        follower, _ = load_policy(checkpoint)
        fc = follower.config  # type: ignore[attr-defined]
        fields = {f.name: getattr(fc, f.name) for f in dataclasses.fields(FollowerConfig)}
        model = VimNet(VimNetConfig(**fields, vmat=False, tmat=False))
        loaded = model.load_state_dict(follower.state_dict(), strict=False)  # type: ignore[attr-defined]
        extra = ("vmatcher.", "tmatcher.", "val_weight", "stop_bias")
        if loaded.unexpected_keys or not all(k.startswith(extra) for k in loaded.missing_keys):
            raise RuntimeError(f"follower weights do not fit VimNet: {loaded}")
    else:
        model, _ = load_policy(checkpoint)  # type: ignore[assignment]
        if row == "follower":
            return model
    model.config = dataclasses.replace(model.config, self_tuning=threshold > 0, backtrack_threshold=threshold,
                                       backtrack_signal=signal, lam=lam)
    return model


def tuned_threshold(row: str, checkpoint: Path, w: dict[str, Any], root: Path, signal: str
                    ) -> tuple[float, dict[str, Any]]:
    """The step-back threshold of ``row`` with the best SPL on the selection episodes (0: off).

    Beside the threshold: each threshold's SPL and SR there (SR recorded, not used to pick).
    """
    trial = {**w, "splits": {"select": w["select"]}}
    spl: dict[str, float] = {}
    sr: dict[str, float] = {}
    for threshold in THRESHOLDS[signal]:
        model = policy_for(row, checkpoint, signal, threshold=threshold)
        metrics, _ = evaluate(model, trial, "select", root / "select.json", w["select_episodes"])
        spl[str(threshold)], sr[str(threshold)] = metrics["spl"], metrics["sr"]
    return float(max(spl, key=lambda k: spl[k])), {"spl": spl, "sr": sr}


def episodes_env(model: torch.nn.Module, w: dict[str, Any], split: str, first: int = 0) -> tuple[Any, ...]:
    scenes = Scenes(w["connectivity"])
    episodes = load_episodes(w["splits"][split])
    episodes = episodes[:first] if first else episodes
    env = make_env(model, scenes, sorted({e.scan for e in episodes}), min(64, len(episodes)),  # type: ignore[arg-type]
                   max_steps=w["max_steps"], builders=builders_for(w["sources"]))
    return scenes, episodes, env


def evaluate(model: torch.nn.Module, w: dict[str, Any], split: str, out: Path, first: int = 0,
             oracle: bool = False) -> tuple[dict[str, float], list[Any]]:
    scenes, episodes, env = episodes_env(model, w, split, first)
    if oracle:  # the step-back signal knows the goal (a diagnostic bound, not an agent)
        model._signal = GoalOracle(episodes, scenes, env.tables.viewpoint_ids, env.batch_size)  # type: ignore[assignment]
    records = greedy_trajectories(model, env, episodes, torch.device("cpu"))  # type: ignore[arg-type]
    write_submission(out, records)
    scores, summary = score_submission(submission_of(records), episodes, scenes, source=str(out))
    return {k: round(float(summary[k]), 4) for k in KEYS}, scores


def measure_signals(checkpoint: Path, w: dict[str, Any]) -> dict[str, Any]:
    """Each step-back signal's AUC / precision at predicting off-path moves, on the selection episodes."""
    model = policy_for("vmat+tmat", checkpoint, "val")
    trial = {**w, "splits": {"select": w["select"]}}
    scenes, episodes, env = episodes_env(model, trial, "select", w["select_episodes"])
    moves = record_moves(model, env, episodes, scenes, torch.device("cpu"))
    off = moves["off"]
    return {"model": "vmat+tmat", "episodes": len(episodes), "off_path": "the move did not bring the agent "
            "closer to the goal (shortest-path metres)",
            "next_best_on_path_when_off": round(float(moves["alt_on"][off].mean()), 4) if off.any() else None,
            **{name: signal_quality(moves[name], off, THRESHOLDS[name][1:]) for name in SIGNALS}}


def save(args: argparse.Namespace, rows: list[dict[str, Any]], extra: dict[str, Any]) -> None:
    """Write the results file (atomic), keeping the rows another world's process wrote meanwhile."""
    key = lambda r: (r["name"], r["split"], r["world"])  # noqa: E731
    mine = {key(r) for r in rows}
    on_disk = json.loads(args.results.read_text()) if args.results.is_file() else {}
    rows = [r for r in on_disk.get("rows", []) if key(r) not in mine] + rows
    extra = {**{k: on_disk[k] for k in KEPT if k in on_disk}, **extra}
    write_json(args.results, {
        "experiment": "vimnet",
        "command": FULL_COMMAND,
        "last_invocation": "python " + " ".join(shlex.quote(a) for a in sys.argv),
        "machine": machine_record(note=LOAD_NOTE),
        "settings": {"iterations": args.iterations, "batch_size": args.batch_size,
                     "eval_every": args.eval_every,
                     "matcher_iterations_of_pretrain_rows": args.matcher_iterations, "signal": args.signal,
                     "heldout": "vlnkit.datasets.heldout.split_heldout, all episodes",
                     "heldout_train_scans": list(HELDOUT_TRAIN_SCANS), "max_steps_r2r": args.max_steps},
        **extra, "rows": rows}, indent=1)
    write_markdown(args.results.with_suffix(".md"), rows)


KEPT = ("backtrack_map", "signal", "paired")
ORDER = ("follower", "+vmat", "+tmat", "+selftune", "vmat+tmat", "vimnet")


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
    extra: dict[str, Any] = {k: old[k] for k in KEPT if k in old}
    suffix = f"-seed{args.seed}" if args.seed else ""
    for world in args.worlds:
        w = procedural(args) if world == "procedural" else real_r2r(args)
        root = args.out / ("procedural" if world == "procedural" else "r2r_heldout")
        if args.compare:
            key = f"{w['world']}: {' vs '.join(args.compare)}"
            extra.setdefault("paired", {})[key] = compare(w, root, *args.compare)
            save(args, rows, extra)
            continue
        wanted = args.rows or list(ROWS)
        checkpoints, walls = {}, {}
        for model in dict.fromkeys(model_of(r) for r in wanted):
            checkpoints[model], walls[model] = train(args, w, model, root)
        if args.measure_signal:
            extra.setdefault("signal", {})[w["world"]] = measure_signals(checkpoints["vmat+tmat"], w)
            save(args, rows, extra)
            print(json.dumps(extra["signal"][w["world"]]), flush=True)
        tuned: dict[str, tuple[float, dict[str, Any]]] = {}
        chosen = argparse.Namespace(**{**vars(args), "signal": pick_signal(args.signal, extra, w["world"])})
        for name in wanted:
            rows = evaluate_row(chosen, w, root, name, suffix, checkpoints, walls, tuned, rows, extra)


def compare(w: dict[str, Any], root: Path, a: str, b: str, draws: int = 2000) -> dict[str, Any]:
    """Per split: mean SR and SPL of ``b`` minus ``a`` on the same episodes, with a bootstrap 95% interval."""
    out: dict[str, Any] = {}
    scenes = Scenes(w["connectivity"])
    rng = np.random.default_rng(0)
    for split in w["splits"]:
        files = [root / f"{name}_{split}.json" for name in (a, b)]
        if not all(f.is_file() for f in files):
            continue
        episodes = load_episodes(w["splits"][split])
        per = []
        for f in files:
            scores, _ = score_submission({r["instr_id"]: r["trajectory"] for r in json.loads(f.read_text())},
                                         episodes, scenes, source=str(f))
            per.append({s.instr_id: (s.sr, s.spl) for s in scores})
        diff = np.array([np.subtract(per[1][i], per[0][i]) for i in per[0]])  # (N, 2)
        boot = diff[rng.integers(0, len(diff), (draws, len(diff)))].mean(1)  # (draws, 2)
        lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
        out[split] = {"episodes": len(diff), "sr_diff": round(float(diff[:, 0].mean()), 4),
                      "sr_ci95": [round(float(lo[0]), 4), round(float(hi[0]), 4)],
                      "spl_diff": round(float(diff[:, 1].mean()), 4),
                      "spl_ci95": [round(float(lo[1]), 4), round(float(hi[1]), 4)]}
    return out


def pick_signal(signal: str, extra: dict[str, Any], world: str) -> str:
    """``signal``, or for ``auto`` the signal of best AUC at predicting off-path moves on ``world``."""
    if signal != "auto":
        return signal
    measured = extra.get("signal", {}).get(world)
    if measured is None:
        raise SystemExit(f"--signal auto: no measurement for {world!r} yet; add --measure-signal")
    return max(SIGNALS, key=lambda name: measured[name]["auc"])


def evaluate_row(args: argparse.Namespace, w: dict[str, Any], root: Path, name: str, suffix: str,
                 checkpoints: dict[str, Path], walls: dict[str, float],
                 tuned: dict[str, tuple[float, dict[str, Any]]], rows: list[dict[str, Any]],
                 extra: dict[str, Any]) -> list[dict[str, Any]]:
    """Score row ``name`` on the world's splits, save the results file after each; the rows out."""
    model_name = model_of(name)
    lam = float(name.removeprefix("vimnet-lam")) if "-lam" in name else 0.75
    threshold = 0.0
    if name in ("+selftune", "vimnet") or "-lam" in name:
        key = "+selftune" if name == "+selftune" else "vimnet"
        if key not in tuned:
            tuned[key] = tuned_threshold(key, checkpoints[model_name], w, root, args.signal)
        threshold = tuned[key][0]
    if name.startswith("vimnet-thr"):
        threshold = float(name.removeprefix("vimnet-thr"))
    if name == ORACLE:
        threshold = 0.5
    for split in w["splits"]:
        if "-lam" in name and split == "val_seen":
            continue  # the sweep is on the unseen splits (the paper's is on test unseen)
        t0 = time.perf_counter()
        model = policy_for(name, checkpoints[model_name], args.signal, lam, threshold)
        out = root / f"{name}{suffix}_{split}.json"
        metrics, scores = evaluate(model, w, split, out, oracle=name == ORACLE)
        row = {"name": name + suffix, "split": split, "world": w["world"], "metrics": metrics,
               "command": command(args, "procedural" if w["world"] != "r2r" else "r2r", name),
               "budget": {"iterations": args.iterations, "wall_s": round(walls[model_name], 1),
                          "eval_wall_s": round(time.perf_counter() - t0, 1)},
               "notes": note(name, args, lam, tuned.get("+selftune" if name == "+selftune" else "vimnet"))}
        rows = [r for r in rows if (r["name"], r["split"], r["world"]) != (row["name"], split, w["world"])]
        rows.append(row)
        old_map = extra.get("backtrack_map", {})
        fresh = not (old_map.get("new") and old_map.get("found"))
        drawn = name.startswith("vimnet") and "-lam" not in name and name != ORACLE
        if drawn and not suffix and threshold > 0 and fresh and split != "val_seen":
            png = REPO / "experiments" / "results" / "vimnet_backtrack.png"
            extra["backtrack_map"] = {**plot_backtrack(root, w, split, scores, png, name), "new": True}
        save(args, rows, extra)
        print(json.dumps(row), flush=True)
    return rows


def note(name: str, args: argparse.Namespace, lam: float, tuned: tuple[float, dict[str, Any]] | None
         ) -> str:
    picked = "" if tuned is None else (f"; step-back signal '{args.signal}', threshold {tuned[0]} picked by"
                                       f" SPL on the selection episodes among {tuned[1]} (0: off)")
    seed = f"; training seed {args.seed}" if args.seed else ""
    if name == "follower":
        return "the follower agent itself" + seed
    if name == "+selftune":
        return ("the follower's weights inside VIM-Net, matchers off, self-tuning on (no extra training)"
                + picked)
    if name.endswith("-pretrain"):
        return (f"the old recipe: {args.matcher_iterations} updates of the matchers stage, then joint; "
                "self-tuning off" + seed)
    if name == ORACLE:
        return ("diagnostic, not an agent: vmat+tmat checkpoint, self-tuning steps back after exactly the "
                "moves that did not get closer to the goal (it knows the goal), then re-chooses" + seed)
    if name.startswith("vimnet-thr"):
        return (f"vmat+tmat checkpoint (joint from the start), self-tuning with signal '{args.signal}' at "
                f"the untuned threshold {name.removeprefix('vimnet-thr')} (for the backtrack map){seed}")
    if name.startswith("vimnet"):
        return (f"vmat+tmat checkpoint (joint from the start), self-tuning, lambda {lam} at evaluation "
                f"(trained with 0.75){picked}{seed}")
    return "joint training from the start, self-tuning off" + seed


if __name__ == "__main__":
    main()
