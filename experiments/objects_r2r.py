"""Objects on real R2R without images: the follower vs the follower + OLC (Ossandón 2023, Tables 6.1 / 6.5).

The splits are the shared ones of :func:`vlnkit.datasets.heldout.split_heldout`: every row trains
the follower on ``R2R_train.json`` minus the episodes of the :data:`HELDOUT_TRAIN_SCANS` (so those
scans are unseen by training), with the same number of iterations, seed, batch and learning rate,
through the library's own code path (``vlnkit.training.runs.run_train`` / ``run_eval``, the calls
``vlnkit train`` / ``vlnkit eval`` make), and scores the checkpoint chosen on the first 300
``val_seen`` episodes (by SPL) on

* ``val_seen``: R2R val_seen minus the episodes of the held-out scans (922 of 1,021: those 99
  are in houses training never saw, so they are not "seen"), and
* ``heldout_train_scans`` (every R2R train episode of the held-out scans: houses never trained on).

The checkpoint is (re)selected here, among the run's kept checkpoints, on those 300 episodes; a
run trained before the split was fixed (its own validation had the 99 unseen episodes in it) is
so re-selected and re-scored without retraining.

Rows (names as issue 10 asks):

* ``follower``: geometry + the pooled REVERIE object vector per view (``features.use_objects``,
  the system of ``experiments/r2r_objects.py``);
* ``follower+olc``: the same + the OLC module (reducer, summary in the LSTM, heading
  similarity, object attention, candidate logits over [feature; object context]), with the
  weights that read the objects zero-initialised (``objects.zero_init``: the candidate key's
  object-context columns and the LSTM's summary columns start at 0, so the agent starts as the
  follower); every ``follower+olc...`` row uses this recipe, ``...@concat`` rows the thesis's
  plain, randomly initialised concatenation (the recipe of every OLC row before 2026-12-23);
* ``follower+olc-summary``: OLC without the object summary (the thesis's "w/o summary");
* ``follower+olc+aux``: OLC + object classification (mpcat40, weight 0.1 as in the thesis).
  Room classification is not in it: the real Matterport region labels (``house_segmentations``)
  are not in the data here.
* ``follower+olc+augment``: OLC + object augmentation (the thesis's future work): in training,
  each object's feature is replaced with probability 0.5 by that of another object of the same
  mpcat40 category in the batch.

Objects: REVERIE BBox, up to 32 per viewpoint (largest box first), each a 50-d GloVe name
vector, its box-centre heading/elevation relative to the agent and its box size.

Reproduce (one CPU core; timings were taken while other jobs shared the machine's 2 cores):

    . .venv/bin/activate
    python experiments/objects_r2r.py --data ../shared/data --out runs/objects_r2r
    python experiments/objects_r2r.py --data ../shared/data --out runs/objects_r2r --only follower+olc

Seeds: ``@seed1`` / ``@seed2`` rows repeat a row with seed 1 / 2; ``--compare`` writes paired SR differences
(bootstrap over R2R paths) of rows and of seed means (``a & b``, ``a & b & c``). That interval is over
episodes only: at this budget two seeds of one row differ by up to ~7.6 SR points on the
held-out scans, so single-seed differences are not evidence of a system difference.

A row whose run folder holds a finished run is re-evaluated, not retrained; the results file
(``experiments/results/objects_r2r.json`` + ``.md``) is rewritten atomically after every row.

Detector noise (``--noise``, after the rows): the trained ``follower+olc`` checkpoint evaluated
on ``heldout_train_scans`` with the noisy-detector transform
(:class:`vlnkit.envs.object_noise.NoisyObjectObservation`, keyed by seed, scan, viewpoint and
object) on its per-object input, one kind at a time: drop (objects missed with probability 0 /
0.25 / 0.5), confuse (reported under another name, same rates) and jitter (box-centre angles
plus N(0, s), box sizes times exp N(0, s), s = 0 / 0.25 / 0.5 rad); rows
``follower+olc@<kind><rate>`` on both splits, plotted in ``objects_r2r_noise.png`` (a confused
name costing more on val_seen than on the held-out houses would say the agent learned the
seen houses' particular objects). The agent was trained on
clean annotations: the curve says how much its decisions lean on the objects, not how an agent
trained with the detector would do. The pooled per-view object vector (the follower's feature,
also an input of the OLC rows) is not perturbed.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from objects_plots import bar_png, line_png
from results_rows import LOAD_NOTE, machine_record

from vlnkit.datasets.heldout import HELDOUT_TRAIN_SCANS, write_heldout_files

# HELDOUT_TRAIN_SCANS: seven of R2R's 61 train scans (every 10th in sorted order), 571 paths,
# 1,714 instructions; training keeps the other 54 scans (4,104 paths, 12,325 instructions).
SPLITS = ("val_seen", "heldout_train_scans")
METRICS = ("sr", "spl", "ne", "osr", "tl", "ndtw")
OLC = {"enabled": True}


@dataclass(frozen=True)
class Row:
    name: str
    objects: dict[str, Any] = field(default_factory=dict)  # FollowerConfig.objects fields
    notes: str = ""
    seed: int | None = None  # None: --seed
    agent: str = "follower"
    model: dict[str, Any] = field(default_factory=dict)  # the agent's config fields besides objects
    transformer: bool = False  # trained at the --transformer-* budget (see parse_args)


# experiments/transformer_r2r.py's settings, with issue 9's cheap-row switches (its /tmp note, commit 420aa3d)
TRANSFORMER = {"panorama": "keys", "text_init": "minilm", "history": "hamt", "layers": 4, "hidden_size": 256,
               "text_frozen_layers": 4, "precision": "bfloat16"}
ZERO = {**OLC, "zero_init": True}  # the rows' recipe since 2026-12-23: the OLC starts as the follower
CONCAT = {**OLC, "zero_init": False}  # the thesis's plain concatenation, randomly initialised
ANGLE1 = {**CONCAT, "angle_repeat": 1}  # the first, 4-d orientation encoding (see the module docstring)
ROWS = (
    Row("follower", {}, "pooled object vector per view (features.use_objects), no OLC"),
    Row("follower+olc", ZERO, "OLC with summary, heading similarity and object attention; its object paths "
        "zero-initialised (objects.zero_init: the candidate key's object-context columns and the LSTM's "
        "summary columns start at 0, so the agent starts as the follower)"),
    Row("follower+olc-summary", {**ZERO, "summary": False}, "OLC without the object summary (zero_init)"),
    Row("follower+olc+aux", {**ZERO, "object_weight": 0.1},
        "OLC + object classification (weight 0.1; zero_init)"),
    Row("follower+olc+augment", {**ZERO, "augment": 0.5},
        "OLC + object augmentation (zero_init): in training each object's feature is swapped, with "
        "probability 0.5 per step, with another same-category object's of the batch"),
    Row("follower@seed1", {}, "the follower row with seed 1 (training-seed noise)", seed=1),
    Row("follower+olc@seed1", ZERO, "the follower+olc row with seed 1 (training-seed noise)", seed=1),
    Row("follower@seed2", {}, "the follower row with seed 2 (training-seed noise)", seed=2),
    Row("follower+olc@seed2", ZERO, "the follower+olc row with seed 2 (training-seed noise)", seed=2),
    Row("transformer", {}, "the transformer agent (experiments/transformer_r2r.py's settings)",
        agent="transformer", model=TRANSFORMER, transformer=True),
    Row("transformer+objtf", {**OLC}, "+ object tokens (the thesis's object transformer)",
        agent="transformer", model=TRANSFORMER, transformer=True),
    Row("transformer+objtf+aux", {**OLC, "object_weight": 0.1}, "+ object tokens, object classification 0.1",
        agent="transformer", model=TRANSFORMER, transformer=True),
    Row("follower+olc@concat", CONCAT, "OLC as the thesis builds it: candidate logits over the plain "
        "concatenation [feature; object context], randomly initialised (objects.zero_init off)"),
    Row("follower+olc@concat@seed1", CONCAT, "follower+olc@concat with seed 1", seed=1),
    Row("follower+olc-summary@concat", {**CONCAT, "summary": False},
        "OLC without the summary, plain concatenation"),
    Row("follower+olc+augment@concat", {**CONCAT, "augment": 0.5},
        "OLC + object augmentation (rate 0.5), plain concatenation"),
    Row("follower+olc@angle1", ANGLE1, "OLC as first built: 4-d orientation [sin h, cos h, sin e, cos e]"),
    Row("follower+olc-summary@angle1", {**ANGLE1, "summary": False}, "OLC w/o summary, 4-d orientation"),
    Row("follower+olc+aux@angle1", {**ANGLE1, "object_weight": 0.1}, "OLC + object cls 0.1, 4-d orientation"),
)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("../shared/data"))
    p.add_argument("--out", type=Path, default=Path("runs/objects_r2r"))
    p.add_argument("--results", type=Path, default=Path(__file__).parent / "results" / "objects_r2r.json")
    p.add_argument("--iterations", type=int, default=600, help="training iterations of every row")
    p.add_argument("--evals", type=int, default=4, help="checkpoints scored on val_seen to pick the best")
    p.add_argument("--eval-episodes", type=int, default=300)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--transformer-iterations", type=int, default=40,
                   help="iterations of the transformer rows (an iteration costs ~20 follower ones)")
    p.add_argument("--transformer-batch-size", type=int, default=16)
    p.add_argument("--transformer-evals", type=int, default=2, help="checkpoints of a transformer row scored")
    p.add_argument("--transformer-lr", type=float, default=1e-4, help="experiments/transformer_r2r.py's")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", nargs="*", default=None, help="row names to run (others kept from the file)")
    p.add_argument("--noise", action="store_true", help="only the detector-noise curve of --noise-source")
    p.add_argument("--noise-source", default="follower+olc", help="the row whose checkpoint --noise perturbs")
    p.add_argument("--rename", nargs="*", default=None, metavar="OLD=NEW",
                   help="only rename rows in the results file (their noise rows and paired differences too) "
                        "and move their run folders; NEW's command is that of its row definition")
    p.add_argument("--plots", action="store_true", help="only redraw the PNGs from the results file")
    p.add_argument("--compare", action="store_true",
                   help="only the paired SR differences (path bootstrap) of the rows' submissions")
    p.add_argument("--merge", nargs="*", type=Path, default=None,
                   help="results files of rows run elsewhere (e.g. in parallel under another --out): "
                        "their rows replace the same-named rows of --results; nothing is trained")
    return p.parse_args()


def split_files(args: argparse.Namespace) -> dict[str, Path]:
    """Train minus the held-out scans, val_seen minus them, and the held-out scans' train episodes (R2R)."""
    return write_heldout_files(args.data / "r2r", args.out / "splits")


def train_values(args: argparse.Namespace, row: Row | None = None) -> dict[str, Any]:
    tf = row is not None and row.transformer
    iterations = args.transformer_iterations if tf else args.iterations
    every = max(1, iterations // (args.transformer_evals if tf else args.evals))
    seed = args.seed if row is None or row.seed is None else row.seed
    return {"iterations": iterations, "batch_size": args.transformer_batch_size if tf else args.batch_size,
            "seed": seed, "lr": args.transformer_lr if tf else args.lr,
            "mode": "teacher", "max_steps": 15, "eval_every": every, "eval_episodes": args.eval_episodes,
            "checkpoint_every": every, "select_metric": "spl", "device": "cpu", "cpu_threads": 1,
            "progress_bar": False}


def _flag(name: str, value: Any) -> str:
    flag = "--" + name.replace("_", "-")
    if isinstance(value, bool):
        return flag if value else "--no-" + flag[2:]
    return f"{flag} {value}"


def command(row: Row, args: argparse.Namespace, files: dict[str, Path], split: str) -> str:
    """The ``vlnkit train`` + ``vlnkit eval`` command lines of one row and split."""
    run = args.out / row.name
    conn = args.data / "mp3d" / "connectivity"
    train = [f"vlnkit train {row.agent} --episodes {files['train']} --val-episodes {files['val_seen']}",
             f"--connectivity {conn} --objects {args.data / 'reverie' / 'BBox'} --out {run}"]
    train += [_flag(k, v) for k, v in train_values(args, row).items()]
    train += [_flag(k, v) for k, v in row.model.items()]
    train += [_flag("objects_" + k, v) for k, v in row.objects.items()]
    evaluate = (f"vlnkit eval {run}/checkpoint --episodes {files[split]} --connectivity {conn} "
                f"--out {run}/{split}_submission.json --device cpu --score")
    return " ".join(train) + " && " + evaluate


def score(checkpoint: Path, episodes: list[Any], scenes: Any, builders: list[Any] | None = None
          ) -> dict[str, float]:
    """Greedy scores of ``checkpoint`` on ``episodes`` (the run's own builders unless ``builders``)."""
    from vlnkit.training.agents import DataSources, builders_for, load_policy, run_sources
    from vlnkit.training.evaluate import evaluate_policy
    from vlnkit.training.rollouts import make_env

    policy, _ = load_policy(checkpoint)
    if builders is None:
        builders = builders_for(run_sources(checkpoint, DataSources()))
    env = make_env(policy, scenes, sorted({e.scan for e in episodes}), 64, max_steps=15, builders=builders)
    return evaluate_policy(policy, env, episodes, scenes, torch.device("cpu"))[0]


def select(run: Path, args: argparse.Namespace, files: dict[str, Path]) -> tuple[Path, dict[int, float]]:
    """The run's kept checkpoint with the best SPL on the first ``--eval-episodes`` val_seen episodes."""
    from vlnkit.training.agents import DataSources, builders_for, run_sources
    from vlnkit.training.runs import episodes_at, scenes_at

    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    episodes = episodes_at(files["val_seen"], scenes)[: args.eval_episodes]
    kept = sorted(p for p in (run / "checkpoints").glob("ckpt_*") if p.is_dir())
    builders = builders_for(run_sources(kept[-1], DataSources()))  # read the annotations once
    spl = {int(p.name.split("_")[-1]): float(score(p, episodes, scenes, builders)["spl"]) for p in kept}
    best = max(spl, key=lambda it: (spl[it], it))
    return run / "checkpoints" / f"ckpt_{best:06d}", spl


def run_row(row: Row, args: argparse.Namespace, files: dict[str, Path]) -> list[dict[str, Any]]:
    """Train (or resume) one row, select its checkpoint, evaluate it on both splits; its two result rows."""
    from vlnkit.agents import registry
    from vlnkit.training.agents import DataSources
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.runs import run_eval, run_train

    run = args.out / row.name
    conn = args.data / "mp3d" / "connectivity"
    sources = DataSources(objects=args.data / "reverie" / "BBox")
    t0 = time.perf_counter()
    values = train_values(args, row)
    model = registry.config_class(row.agent).from_dict({**row.model, "objects": row.objects})
    run_train(row.agent, files["train"], run, config=TrainConfig.from_dict(values), model=model,
              connectivity=conn, val_episodes=files["val_seen"], sources=sources)
    train_s = time.perf_counter() - t0
    previous = {(r["name"], r["split"]): r for r in _results(args)}
    if (row.name, "val_seen") in previous and "train_wall_s" in previous[(row.name, "val_seen")]["budget"]:
        train_s = previous[(row.name, "val_seen")]["budget"]["train_wall_s"]  # a rescore keeps its time
    elif (row.name, "val_seen") in previous and train_s < 60:  # trained before this field existed
        train_s = previous[(row.name, "val_seen")]["budget"].get("wall_s", train_s)
    checkpoint, spl = select(run, args, files)
    picked = ", ".join(f"{it}: {v:.3f}" for it, v in spl.items())
    out = []
    for split in SPLITS:
        t1 = time.perf_counter()
        scores = run_eval(checkpoint, files[split], run / f"{split}_submission.json",
                          connectivity=conn, batch_size=64, device="cpu", score=True)
        if scores is None:
            raise RuntimeError("run_eval(score=True) returned no scores")
        out.append({"name": row.name, "split": split, "world": "r2r",
                    "metrics": {k: round(float(scores[k]), 4) for k in METRICS},
                    "command": command(row, args, files, split),
                    "budget": {"iterations": values["iterations"], "batch_size": values["batch_size"],
                               "wall_s": round(train_s, 1),
                               "train_wall_s": round(train_s, 1),
                               "eval_wall_s": round(time.perf_counter() - t1, 1)},
                    "notes": f"{row.notes}; seed {train_values(args, row)['seed']}; checkpoint of iteration "
                             f"{checkpoint.name.split('_')[-1].lstrip('0')} (best SPL on the first "
                             f"{args.eval_episodes} val_seen episodes among the kept checkpoints: {picked}); "
                             f"{int(scores['num_episodes'])} episodes"})
        print(json.dumps(out[-1]["metrics"] | {"row": row.name, "split": split}), flush=True)
    return out


def _results(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The rows of the results file (none when there is no file yet)."""
    return json.loads(args.results.read_text())["rows"] if args.results.is_file() else []


NOISE_KINDS = ("drop", "confuse", "jitter")
NOISE_RATES = (0.0, 0.25, 0.5)  # drop / confuse: probabilities; jitter: std in radians (and log box size)


def noise_row(args: argparse.Namespace, source: str, checkpoint: Path, split: str, kind: str, rate: float,
              scores: dict[str, float], wall: float) -> dict[str, Any]:
    """One result row of :func:`noise_rows`."""
    return {"name": f"{source}@{kind}{rate:g}", "split": split, "world": "r2r",
            "metrics": {k: round(float(scores[k]), 4) for k in METRICS},
            "command": noise_command(args, source),
            "budget": {"iterations": args.iterations, "eval_wall_s": wall},
            "notes": f"{source}'s checkpoint {checkpoint.name} (trained on clean annotations) with the noisy "
                     f"detector {kind} = {rate:g} on its per-object input, seed {args.seed}; the noise is "
                     "keyed by (seed, scan, viewpoint, object slot); the pooled per-view object vector (the "
                     f"follower's feature) stays clean; {int(scores['num_episodes'])} episodes"}


def noise_command(args: argparse.Namespace, source: str) -> str:
    """The command line that reruns :func:`noise_rows` of ``source``."""
    return (f"python experiments/objects_r2r.py --data {args.data} --out {args.out} "
            f"--iterations {args.iterations} --noise --noise-source {source}")


def noise_rows(args: argparse.Namespace, files: dict[str, Path], source: str) -> list[dict[str, Any]]:
    """``source``'s checkpoint on both splits under a noisy detector: each kind at each rate."""
    from vlnkit.envs.object_instances import PanoramaObjectObservation
    from vlnkit.envs.object_noise import DetectorNoiseConfig, NoisyObjectObservation
    from vlnkit.training.agents import DataSources, builders_for
    from vlnkit.training.runs import episodes_at, scenes_at

    checkpoint, _ = select(args.out / source, args, files)
    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    clean = builders_for(DataSources(objects=args.data / "reverie" / "BBox"))  # read once, wrapped per rate
    rows: list[dict[str, Any]] = []
    for split in SPLITS:
        episodes = episodes_at(files[split], scenes)
        no_noise: tuple[dict[str, float], float] | None = None  # rate 0 is the same for every kind
        for kind in NOISE_KINDS:
            for rate in NOISE_RATES:
                if rate == 0.0 and no_noise is not None:
                    scores, wall = no_noise
                else:
                    noise = DetectorNoiseConfig(**{kind: rate}, seed=args.seed)
                    builders = [NoisyObjectObservation(b, noise) if isinstance(b, PanoramaObjectObservation)
                                else b for b in clean]
                    t0 = time.perf_counter()
                    scores = score(checkpoint, episodes, scenes, builders)
                    wall = round(time.perf_counter() - t0, 1)
                    no_noise = (scores, wall) if rate == 0.0 else no_noise
                rows.append(noise_row(args, source, checkpoint, split, kind, rate, scores, wall))
                print(json.dumps(rows[-1]["metrics"] | {"row": rows[-1]["name"], "split": split}), flush=True)
    return rows


def is_noise_row(name: str) -> bool:
    """Whether a row name is one of :func:`noise_rows`' (``...@drop0.25``; drop 1 of older files too)."""
    tail = name.rsplit("@", 1)[-1] if "@" in name else ""
    return any(tail.startswith(kind) for kind in NOISE_KINDS)


PAIRS = (("follower+olc", "follower"), ("follower+olc-summary", "follower"), ("follower+olc+aux", "follower"),
         ("follower@seed1", "follower"), ("follower+olc@seed1", "follower@seed1"),
         ("follower+olc & follower+olc@seed1", "follower & follower@seed1"),
         ("follower+olc@seed2", "follower@seed2"), ("follower@seed2", "follower"),
         ("follower+olc & follower+olc@seed1 & follower+olc@seed2",
          "follower & follower@seed1 & follower@seed2"),
         ("follower+olc", "follower+olc@concat"), ("follower+olc@seed1", "follower+olc@concat@seed1"),
         ("follower+olc & follower+olc@seed1", "follower+olc@concat & follower+olc@concat@seed1"),
         ("follower+olc@concat", "follower"), ("follower+olc@concat@seed1", "follower@seed1"),
         ("follower+olc@concat & follower+olc@concat@seed1", "follower & follower@seed1"),
         ("follower+olc-summary", "follower+olc"), ("follower+olc+augment", "follower+olc"),
         ("follower+olc+augment@concat", "follower+olc@concat"), ("follower+olc@angle1", "follower"),
         ("follower+olc-summary@angle1", "follower"), ("follower+olc+aux@angle1", "follower"),
         ("transformer+objtf", "transformer"), ("transformer+objtf+aux", "transformer"))
# A side "a & b" is the per-episode mean success of rows a and b (here: two training seeds).


def paired_differences(args: argparse.Namespace, files: dict[str, Path], reps: int = 2000
                       ) -> dict[str, dict[str, Any]]:
    """Per (row, baseline, split): SR(row) - SR(baseline) on the same episodes, with a 95% interval
    from a paired bootstrap over R2R paths (a path's three instructions are resampled together)."""
    import numpy as np

    from vlnkit.datasets.submission import read_submission
    from vlnkit.evaluation.scorer import score_submission
    from vlnkit.training.runs import episodes_at, scenes_at

    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    out: dict[str, dict[str, Any]] = {}
    for split in SPLITS:
        episodes = episodes_at(files[split], scenes)
        success: dict[str, dict[str, float]] = {}
        for name in {n for pair in PAIRS for side in pair for n in side.split(" & ")}:
            path = args.out / name / f"{split}_submission.json"
            if path.is_file():
                scores, _ = score_submission(read_submission(path), episodes, scenes)
                success[name] = {s.instr_id: s.sr for s in scores}
        paths = sorted({e.instr_id.rsplit("_", 1)[0] for e in episodes})
        rng = np.random.default_rng(0)
        draws = rng.integers(0, len(paths), size=(reps, len(paths)))  # (R, P) resampled paths
        for side in {side for pair in PAIRS for side in pair if " & " in side}:
            names = side.split(" & ")
            if all(n in success for n in names):
                success[side] = {i: sum(success[n][i] for n in names) / len(names) for i in success[names[0]]}
        for row, base in PAIRS:
            if row not in success or base not in success:
                continue
            diff = {p: [0.0, 0] for p in paths}  # path -> [sum of SR differences, episodes]
            for iid, sr in success[row].items():
                d = diff[iid.rsplit("_", 1)[0]]
                d[0] += sr - success[base][iid]
                d[1] += 1
            total, count = np.array([diff[p][0] for p in paths]), np.array([diff[p][1] for p in paths])
            boot = total[draws].sum(1) / count[draws].sum(1)  # (R,)
            lo, hi = np.percentile(boot, [2.5, 97.5])
            out[f"{row} - {base} @ {split}"] = {
                "sr_points": round(100 * total.sum() / count.sum(), 1),
                "ci95_points": [round(100 * lo, 1), round(100 * hi, 1)], "episodes": int(count.sum()),
                "date": time.strftime("%Y-%m-%d")}  # when compared (entries without one: 2026-12-16)
    return out


def noise_png(args: argparse.Namespace, noisy: list[dict[str, Any]]) -> None:
    """``objects_r2r_noise.png``: SR of the noise rows' source against each kind's rate, on both splits."""
    if not noisy:
        return
    source = noisy[0]["name"].rsplit("@", 1)[0]
    sr = {(r["name"], r["split"]): r["metrics"]["sr"] for r in noisy}
    short = {"val_seen": "seen", "heldout_train_scans": "heldout"}
    line_png(args.results.with_name("objects_r2r_noise.png"), list(NOISE_RATES),
             {f"{k} {short[s]}": [sr[(f"{source}@{k}{x:g}", s)] for x in NOISE_RATES]
              for s in SPLITS for k in NOISE_KINDS},
             "noise rate (drop, confuse: probability; jitter: std, radians)", "SR",
             f"{source} under a noisy detector (trained on clean annotations)", y_range=(0.15, 0.32))


def augment_png(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    """``objects_r2r_augment.png``: val_seen and heldout SR of the follower, OLC and OLC + augmentation."""
    sr = {(r["name"], r["split"]): r["metrics"]["sr"] for r in rows}
    names = [n for n in ("follower", "follower+olc", "follower+olc+augment") if (n, SPLITS[1]) in sr]
    if "follower+olc+augment" not in names:
        return
    bar_png(args.results.with_name("objects_r2r_augment.png"), names,
            {f"{split} SR": [sr[(n, split)] for n in names] for split in SPLITS}, "SR",
            "object augmentation on/off: seen vs held-out houses (same budget)")


def gap_notes(rows: list[dict[str, Any]]) -> dict[str, str]:
    """Per row name: its val_seen - heldout SR gap in points."""
    sr = {(r["name"], r["split"]): r["metrics"]["sr"] for r in rows}
    return {name: f"{100 * (sr[(name, 'val_seen')] - sr[(name, 'heldout_train_scans')]):+.1f}"
            for name, split in sr if split == "val_seen" and (name, "heldout_train_scans") in sr}


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown table: one line per row name, both splits side by side, and the seen/unseen gap."""
    by = {(r["name"], r["split"]): r for r in rows}
    gaps = gap_notes(rows)
    head = ("| row | iterations | val_seen TL | NE | SR | SPL | OSR | heldout TL | NE | SR | SPL | OSR "
            "| SR gap (pts) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    lines = [head]
    for name in dict.fromkeys(r["name"] for r in rows):
        cells = []
        for split in SPLITS:
            m = by.get((name, split), {}).get("metrics")
            cells += ["-"] * 5 if m is None else [f"{m['tl']:.2f}", f"{m['ne']:.2f}", f"{100 * m['sr']:.1f}",
                                                   f"{100 * m['spl']:.1f}", f"{100 * m['osr']:.1f}"]
        iters = by.get((name, "val_seen"), {}).get("budget", {}).get("iterations", "-")
        lines.append(f"| {name} | {iters} | " + " | ".join(cells) + f" | {gaps.get(name, '-')} |")
    return "\n".join(lines)


def write_results(args: argparse.Namespace, rows: list[dict[str, Any]],
                  paired: dict[str, dict[str, Any]] | None = None) -> None:
    """The results JSON (RESULTS.md's shape) and its markdown table, atomically."""
    from vlnkit.io import atomic_open, write_json

    if paired is None and args.results.is_file():
        paired = json.loads(args.results.read_text()).get("paired_sr_differences")

    out = {"experiment": "objects_r2r",
           "command": "python experiments/objects_r2r.py --data ../shared/data --out runs/objects_r2r "
                      f"--iterations {args.iterations}",
           "machine": machine_record(note=LOAD_NOTE),
           "settings": {"iterations": args.iterations, "evals": args.evals,
                        "eval_episodes": args.eval_episodes,
                        "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed, "mode": "teacher",
                        "max_objects": 32, "heldout_train_scans": list(HELDOUT_TRAIN_SCANS),
                        "images": False,
                        "transformer_rows": {"iterations": args.transformer_iterations,
                                             "batch_size": args.transformer_batch_size,
                                             "lr": args.transformer_lr, "evals": args.transformer_evals,
                                             "model": TRANSFORMER}},
           "seen_unseen_sr_gap_points": gap_notes(rows),
           "paired_sr_differences": paired,
           "rows": rows}
    write_json(args.results, out, indent=1)
    with atomic_open(args.results.with_suffix(".md")) as f:
        f.write("# objects_r2r\n\n" + table(rows) + "\n")


def _pair_rows(key: str) -> list[str]:
    """The row names of a paired-difference key ``"a & b - c @ split"``."""
    return [n for side in key.rsplit(" @ ", 1)[0].split(" - ") for n in side.split(" & ")]


def _renamed(name: str, names: dict[str, str]) -> str:
    """``name`` under ``names`` (OLD -> NEW), noise rows (``OLD@drop0.25``) included."""
    if name in names:
        return names[name]
    head, _, tail = name.rpartition("@")
    return f"{names[head]}@{tail}" if head in names and is_noise_row(name) else name


def rename_rows(args: argparse.Namespace, files: dict[str, Path], names: dict[str, str]) -> None:
    """Rows OLD -> NEW in the results file (metrics kept, the command and a note updated), the paired
    differences that name them, and their run folders under ``--out``."""
    defined = {r.name: r for r in ROWS}
    missing = [new for new in names.values() if new not in defined]
    if missing:
        raise SystemExit(f"--rename: {missing[0]!r} is not a row of this script (add its Row first)")
    data = json.loads(args.results.read_text())
    clash = sorted(({r["name"] for r in data["rows"]} - set(names)) & set(names.values()))
    if clash:
        raise SystemExit(f"--rename: the results file already has a row {clash[0]!r}")
    rows = []
    for r in data["rows"]:
        new = _renamed(r["name"], names)
        if new != r["name"]:
            old = r["name"]
            note = r.get("notes", "") + f"; this row was named {old} until 2026-12-23"
            r = {**r, "name": new, "notes": note,
                 "command": noise_command(args, new.rsplit("@", 1)[0]) if new not in defined
                 else command(defined[new], args, files, r["split"])}
        rows.append(r)
    paired = {}
    for key, value in (data.get("paired_sr_differences") or {}).items():
        pair, split = key.rsplit(" @ ", 1)
        row, base = pair.split(" - ")
        row, base = (" & ".join(_renamed(n, names) for n in side.split(" & ")) for side in (row, base))
        paired[f"{row} - {base} @ {split}"] = value
    moving = [(old, new) for old, new in names.items() if (args.out / old).is_dir()]
    for old, _ in moving:  # through a temporary name, so OLD -> NEW and NEW -> OTHER may go together
        (args.out / old).rename(args.out / f".renaming-{old}")
    for old, new in moving:
        (args.out / f".renaming-{old}").rename(args.out / new)
    write_results(args, rows, paired)
    print(table(rows))


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    files = split_files(args)
    kept: list[dict[str, Any]] = []
    if (args.only is not None or args.noise) and args.results.is_file():
        kept = [r for r in json.loads(args.results.read_text())["rows"]
                if r["name"] not in (args.only or [])
                and not (args.noise and is_noise_row(r["name"])
                         and r["name"].rsplit("@", 1)[0] == args.noise_source)]
    rows = list(kept)
    if args.merge is not None:
        merged = {(r["name"], r["split"]): r for r in json.loads(args.results.read_text())["rows"]}
        for path in args.merge:
            merged.update({(r["name"], r["split"]): r for r in json.loads(path.read_text())["rows"]})
        order = [r.name for r in ROWS]
        rows = sorted(merged.values(), key=lambda r: (order.index(r["name"]) if r["name"] in order else 99,
                                                      r["name"], SPLITS.index(r["split"])))
        write_results(args, rows)
        print(table(rows))
        return
    if args.compare:
        old = json.loads(args.results.read_text())
        kept = {k: v for k, v in (old.get("paired_sr_differences") or {}).items()
                if "date" in v or not any((args.out / n).is_dir() for n in _pair_rows(k))}
        paired = {**kept, **paired_differences(args, files)}  # undated entries of rerun rows are stale
        rows = old["rows"]
        write_results(args, rows, paired)
        augment_png(args, rows)
        print(json.dumps(paired, indent=1))
        return
    if args.rename is not None:
        rename_rows(args, files, dict(pair.split("=", 1) for pair in args.rename))
        return
    if args.noise:
        noisy = noise_rows(args, files, args.noise_source)
        write_results(args, rows + noisy)
        noise_png(args, noisy)
        print(table(rows + noisy))
        return
    if args.plots:
        rows = _results(args)
        noise_png(args, [r for r in rows if is_noise_row(r["name"])
                         and r["name"].rsplit("@", 1)[0] == args.noise_source])
        augment_png(args, rows)
        return
    for row in ROWS:
        if args.only is not None and row.name not in args.only:
            continue
        rows = [r for r in rows if r["name"] != row.name] + run_row(row, args, files)
        order = [r.name for r in ROWS]
        rows.sort(key=lambda r: (order.index(r["name"]) if r["name"] in order else 99,
                                 SPLITS.index(r["split"])))
        write_results(args, rows)
    print(table(rows))
    print("top-level command: python " + " ".join(shlex.quote(a) for a in sys.argv))


if __name__ == "__main__":
    main()
