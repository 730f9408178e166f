"""INTUIT-VLNCE on a procedural world: does predicting the next I actions help a CMA agent navigate?

Rows on the world's R2R-CE val_unseen houses (RESULTS.md's shape; written after every row,
resumable: a row already in the results file is skipped, a run folder is resumed):

- ``random`` (uniform actions) and ``seq2seq`` (VLN-CE's seq2seq, PM + IW, shortest-path oracle);
- ``cma/{oracle}/{tf|dagger}/i{I}[/{uniform|decay}]``: CMA + PM (alpha 1) + IW (omega from the
  oracle on the data), trained by teacher forcing or DAgger (P = 0.5, the updates split over the
  rounds) with the shortest-path or LAW oracle, and I intuition steps weighted uniformly (the
  thesis) or by geometric decay (its proposed fix; ratio ``--decay``);
- ``seq2seq/dagger``: the seq2seq row trained by DAgger with the CMA DAgger rows' settings.
  DAgger rows collect ``--dagger-rounds`` x ``--dagger-episodes`` episodes (default 3 x 15, the
  40-house rows; 3 x 250 = 750 matches the episodes a 150-update teacher-forced row rolls out).
  Another aggregate than 3 x 15 is another row: ``NAME/{R}x{E}``, e.g. ``cma/law/dagger/i1/3x100``.
  ``--dagger-relabel R`` labels STOP a STOP that ends a collected episode less than R m from the
  goal (the oracle says STOP only at the goal); rows ``NAME/relabelR/...``.
  ``--teacher-fine-tune`` (with ``--dagger-from-tf N``) fine-tunes teacher-forced rows too from their
  own TF@N checkpoint with a fresh Adam (rows ``NAME/freshadam@tfN+ITERATIONS``; ``NAME@2N`` resumed
  the run, Adam included); ``--carry-adam`` loads the checkpoint's Adam state in any fine-tune
  (rows ``.../carryadam...``).
- ``--no-instruction``: the no-instruction ablation of any trained row (rows ``NAME/no-instruction``):
  every instruction is replaced by the one token ``<UNK>`` at training and evaluation time (the
  model config's ``instruction_ablation``, stored with the checkpoint); the vocabulary, the initial
  weights and everything else are the row's own, so it pairs with the row of the same seed.

Every trained row gets the same budget: ``--iterations`` optimizer updates of ``--batch-size``
episodes (DAgger rows also spend rollouts collecting their aggregate, which makes no update).
Metrics are the continuous scorer's (sr, spl, ndtw, ne, osr, tl) plus ``wa`` (waypoint accuracy:
reference waypoints passed within 0.5 m), ``steps`` (actions per episode) and ``collisions``
(forward steps stopped by geometry, per episode). Observations are rendered at 96 x 96 px with a
0.1 m / 5 deg pose lattice (nearest pose; features cached once per lattice pose and shared by
all rows); timings were taken while other jobs shared the machine's 2 cores.

Worlds (``--paths``): ``short`` (the default) has 40 houses (seed 1; 28 train, 8 val_unseen)
with 6 reference paths each of 2-3 edges and 4-8 m; ``r2r`` is the earlier 10-house world (seed
0) of R2R-length paths (4-7 edges, 5-20 m). CMA fits r2r's 7 training houses (SR 0.67 on
training episodes) but reaches SR 0.04 on its 2 unseen houses: too few houses and too long paths
for the budget two cores allow, so the grid moved to ``short`` (more houses, shorter paths). The
issue fixes the env and agent, not the world size. Rows carry their world in ``world``.
``short80`` is ``short`` with 80 houses (56 train, 16 val_unseen); ``short80k3`` is ``short80`` with
``WorldConfig.goals_per_start`` 3 (each start pose has 3 goals more than 6 m apart, so that without
the instruction an agent finds its goal only by chance; world ``procedural-80-seed1-short-k3``).
``short160k3`` is ``short80k3`` with 160 houses (112 train, 32 val_unseen; world
``procedural-160-seed1-short-k3``), for the question whether more training houses let the agents
read the instruction.

Rows of training seed N > 0 are ``NAME/seedN``; ``seed_means`` (and a table in the markdown)
gives each row's mean and sample sd over its seeds, derived from the rows. ``--tag-iterations``
rows ``NAME@N`` continue the seed's longest shorter ``NAME@M`` run, else its grid run, to N updates
(a longer-budget probe). Each trained row writes its per-episode scores, start pose, goal and end
point to ``val_unseen_outcomes.json`` in its run folder (for paired and per-start-pose analyses).

    python experiments/intuit_world.py --out /tmp/vlnkit/intuit                 # every row, seed 0
    python experiments/intuit_world.py --out /tmp/vlnkit/intuit --seeds 0 1 2 \
        --rows random seq2seq cma/law/tf/i1 cma/law/tf/i15/uniform cma/law/tf/i15/decay
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import re
import shutil
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import torch
from results_rows import cpu_model

from vlnkit.agents.baselines import make_continuous_baseline
from vlnkit.agents.cma import CMAConfig, Seq2SeqCEConfig
from vlnkit.envs.egocentric import EgocentricConfig
from vlnkit.io import exclusive_lock, read_json, write_json
from vlnkit.scenes.procedural.worldmaps import WorldMaps
from vlnkit.training.agents import load_policy
from vlnkit.training.continuous import ContinuousTrainConfig
from vlnkit.training.continuous_eval import (
    episode_scores,
    greedy_continuous,
    rollout_continuous,
    score_rollouts,
)
from vlnkit.training.continuous_runs import (
    egocentric_builder,
    make_continuous_env,
    read_ce_episodes,
    run_train_continuous,
)

WORLDS: dict[str, dict[str, Any]] = {  # --paths: the WorldConfig of each world the grid was run on
    "short": {
        "houses": 40,
        "seed": 1,
        "paths_per_house": 6,
        "min_edges": 2,
        "max_edges": 3,
        "min_length": 4.0,
        "max_length": 8.0,
    },
    "r2r": {"houses": 10, "seed": 0, "paths_per_house": 12},
}
WORLDS["short80"] = {**WORLDS["short"], "houses": 80}  # twice the houses: 56 train, 16 val_unseen
# The same 80 houses and splits (same seed and generator), but the 6 paths of a house are 2 groups of 3
# that share a start pose and end > 6 m apart: without the instruction the goal is a 1-in-3 guess.
WORLDS["short80k3"] = {**WORLDS["short80"], "goals_per_start": 3}
# Twice the houses again (112 train, 32 val_unseen): house i is the same house in every world of seed 1,
# the roles are drawn anew (val_unseen houses the depth encoder trained on are dropped from scoring).
WORLDS["short160k3"] = {**WORLDS["short80k3"], "houses": 160}
OMEGAS: dict[str, float] = {}  # oracle -> inflection coefficient on the training episodes
CHECKPOINT_EVERY = 25
DAGGER_ROUNDS, DAGGER_EPISODES = 3, 15  # the defaults the 40-house DAgger rows ran with
RESULTS = Path(__file__).resolve().parent / "results" / "intuit_world.json"
METRICS = ("sr", "spl", "ndtw", "wa", "ne", "osr", "tl", "steps", "collisions", "sr_stop", "stopped")
# (name, agent, oracle, mode, I, weighting), in the order they run (most informative first)
GRID = [
    ("cma/shortest/tf/i1", "cma", "shortest", "teacher", 1, "uniform"),
    ("seq2seq", "seq2seq_ce", "shortest", "teacher", 1, "uniform"),
    ("cma/law/tf/i1", "cma", "law", "teacher", 1, "uniform"),
    ("cma/law/tf/i15/uniform", "cma", "law", "teacher", 15, "uniform"),
    ("cma/law/tf/i15/decay", "cma", "law", "teacher", 15, "decay"),
    ("cma/law/dagger/i15/uniform", "cma", "law", "dagger", 15, "uniform"),
    ("cma/law/dagger/i15/decay", "cma", "law", "dagger", 15, "decay"),
    ("cma/law/dagger/i1", "cma", "law", "dagger", 1, "uniform"),
    ("seq2seq/dagger", "seq2seq_ce", "shortest", "dagger", 1, "uniform"),
    ("cma/law/tf/i5/uniform", "cma", "law", "teacher", 5, "uniform"),
    ("cma/law/tf/i5/decay", "cma", "law", "teacher", 5, "decay"),
    ("cma/shortest/dagger/i1", "cma", "shortest", "dagger", 1, "uniform"),
    ("cma/shortest/tf/i15/uniform", "cma", "shortest", "teacher", 15, "uniform"),
    ("cma/shortest/tf/i15/decay", "cma", "shortest", "teacher", 15, "decay"),
]


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--world",
        type=Path,
        default=None,
        help="a built world of --paths; default /tmp/vlnkit/intuit_world_{paths}, built when absent",
    )
    p.add_argument("--paths", choices=sorted(WORLDS), default="short", help="which world (see above)")
    p.add_argument(
        "--depth-encoder",
        type=Path,
        default=None,
        help="reuse this pretrained depth encoder (else pretrained on the world's training houses)",
    )
    p.add_argument(
        "--out", type=Path, required=True, help="folder of the runs, depth encoder and feature cache"
    )
    p.add_argument("--iterations", type=int, default=150, help="optimizer updates per trained row")
    p.add_argument("--batch-size", type=int, default=5)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--decay", type=float, default=0.5, help="m_{i+1} / m_i of the decaying weights")
    p.add_argument(
        "--dagger-from-tf",
        type=int,
        default=0,
        help="DAgger rows start from the same seed's teacher-forced row's checkpoint at this many updates "
        "(INTUIT-VLNCE's fine-tune phase; rows NAME/RxE@tfN+ITERATIONS); 0: from scratch",
    )
    p.add_argument("--dagger-rounds", type=int, default=DAGGER_ROUNDS, help="DAgger rows: rounds")
    p.add_argument(
        "--dagger-episodes",
        type=int,
        default=DAGGER_EPISODES,
        help="DAgger rows: episodes collected per round (rounds x episodes = the aggregate's size)",
    )
    p.add_argument(
        "--dagger-relabel",
        type=float,
        default=0.0,
        help="DAgger rows: a STOP ending a collected episode less than this many geodesic metres from "
        "the goal is labelled STOP (rows NAME/relabelR/...; 3 = the success radius); 0: the oracle's labels",
    )
    p.add_argument(
        "--teacher-fine-tune",
        action="store_true",
        help="with --dagger-from-tf N: teacher-forced rows also start a fresh run from their own TF@N "
        "checkpoint (rows NAME/freshadam@tfN+ITERATIONS, or /carryadam with --carry-adam)",
    )
    p.add_argument(
        "--carry-adam",
        action="store_true",
        help="with --dagger-from-tf: the fine-tune loads the checkpoint's Adam state "
        "(rows .../carryadam...); default a fresh Adam",
    )
    p.add_argument(
        "--no-instruction",
        action="store_true",
        help="trained rows see the one token <UNK> instead of every instruction, in training and "
        "evaluation (rows NAME/no-instruction; the ablation pairs with NAME of the same seed; with "
        "--tag-iterations, NAME/no-instruction@N continues NAME/no-instruction's run)",
    )
    p.add_argument("--eval-every", type=int, default=1, help="score every k-th val_unseen episode")
    p.add_argument("--rows", nargs="*", default=None, help="only these rows (random included when named)")
    p.add_argument("--results", type=Path, default=RESULTS)
    p.add_argument("--seed", type=int, default=0, help="training seed; rows of seed N > 0 are NAME/seedN")
    p.add_argument(
        "--seeds", type=int, nargs="+", default=None, help="run the rows once per seed (overrides --seed)"
    )
    p.add_argument(
        "--select-every",
        type=int,
        default=0,
        help="evaluate on val_seen every k updates and score the checkpoint of best val_seen SPL "
        "(rows NAME@ITERATIONS+valseen); 0: score the last checkpoint",
    )
    p.add_argument(
        "--select-episodes",
        type=int,
        default=0,
        help="--select-every: this many val_seen episodes, evenly spaced over the file; 0 all",
    )
    p.add_argument(
        "--encoder-world",
        type=Path,
        default=None,
        help="the world whose training houses --depth-encoder was pretrained on: val_unseen episodes "
        "in those houses are not scored (the encoder must not have seen a scored house)",
    )
    p.add_argument(
        "--score-runs-of",
        type=Path,
        default=None,
        help="train nothing: score the runs of this --out folder (trained on the --score-runs-paths "
        "world) on this world's val_unseen; rows NAME[trained on WORLD]",
    )
    p.add_argument("--score-runs-paths", choices=sorted(WORLDS), default="short")
    p.add_argument(
        "--tag-iterations",
        action="store_true",
        help="name rows NAME@ITERATIONS (a longer-budget diagnostic beside the grid), continuing "
        "the seed's longest shorter NAME@M run folder, else the grid row's, when there is one",
    )
    args = p.parse_args(argv)
    if args.select_every and args.tag_iterations:
        p.error("--select-every trains its own run; it does not continue a grid row (--tag-iterations)")
    if args.score_runs_of is not None and (args.select_every or args.tag_iterations):
        p.error("--score-runs-of scores grid rows' runs as they are; it trains nothing")
    if args.select_every < 0 or args.select_episodes < 0:
        p.error("--select-every and --select-episodes take an integer >= 0")
    if args.dagger_relabel < 0:
        p.error("--dagger-relabel takes a distance >= 0 (metres)")
    if args.dagger_rounds < 1 or args.dagger_episodes < 1 or args.dagger_from_tf < 0:
        p.error("--dagger-rounds and --dagger-episodes take an integer >= 1, --dagger-from-tf >= 0")
    if args.dagger_from_tf and (args.tag_iterations or args.select_every or args.score_runs_of):
        p.error("--dagger-from-tf trains its own run from a teacher-forced checkpoint")
    if args.no_instruction and (args.dagger_from_tf or args.score_runs_of):
        p.error("--no-instruction trains its own run (it fine-tunes or scores none of the instructed runs)")
    if (args.teacher_fine_tune or args.carry_adam) and not args.dagger_from_tf:
        p.error("--teacher-fine-tune and --carry-adam fine-tune a checkpoint: give --dagger-from-tf N")
    if args.world is None:
        args.world = Path(f"/tmp/vlnkit/intuit_world_{args.paths}")
    if args.seeds is None:
        args.seeds = [args.seed]
    args.seed = args.seeds[0]
    return args


def world_name(paths: str) -> str:
    """The ``world`` of a row: procedural-10-seed0 (r2r), procedural-{40,80}-seed1-short[-k3]."""
    w = WORLDS[paths]
    name = f"procedural-{w['houses']}-seed{w['seed']}" + ("-short" if paths.startswith("short") else "")
    return name + (f"-k{w['goals_per_start']}" if "goals_per_start" in w else "")


def ensure_world(world: Path, paths: str) -> None:
    if (world / "r2r_ce" / "val_unseen").is_dir():
        return
    from vlnkit.worlds.build import build_world
    from vlnkit.worlds.config import WorldConfig

    build_world(WorldConfig(features=False, **WORLDS[paths]), world)


def load_results(args: argparse.Namespace) -> dict[str, Any]:
    if args.results.is_file():
        data: dict[str, Any] = read_json(args.results)
        return data
    return {
        "experiment": "intuit_world",
        "command": "python experiments/intuit_world.py --out /tmp/vlnkit/intuit",
        "machine": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "threads": 1,
            "device": "cpu",
            "cpu": cpu_model(),  # trained rows differ across CPU types at the seed-noise level
            "note": "timings taken while other jobs shared the 2 cores",
        },
        "settings": {},
        "rows": [],
    }


OUTCOMES = "val_unseen_outcomes.json"  # a trained row's per-episode scores, in its run folder


def eval_policy(
    args: argparse.Namespace,
    checkpoint: Path,
    val: list[Any],
    ego: EgocentricConfig,
    outcomes: Path | None = None,
) -> dict[str, float]:
    """The checkpoint's greedy scores on ``val``; with ``outcomes``, each episode's written there too."""
    policy, _ = load_policy(checkpoint)
    maps = WorldMaps(args.world)
    builder, _ = egocentric_builder(maps, sorted({e.scan for e in val}), ego, [], None, print)
    env = make_continuous_env(maps, val, builder, 12, 500, "val_unseen")
    sub, coll = greedy_continuous(policy, env, val, torch.device("cpu"))
    builder.save_cache()
    rows = episode_scores(sub, coll, val, env)
    if outcomes is not None:
        write_outcomes(outcomes, rows, sub, val, checkpoint)
    return score_rollouts(sub, coll, val, env, per_episode=rows)


def write_outcomes(
    path: Path,
    rows: list[dict[str, Any]],
    sub: dict[str, list[dict[str, Any]]],
    val: list[Any],
    checkpoint: Path,
) -> None:
    """Per scored episode: its scores, start pose, goal and end point (paired and per-pose analyses
    need them; the row's metrics are their means)."""
    episodes = []
    for ep, row in zip(val, rows, strict=True):
        info = ep.continuous
        episodes.append(
            {
                **row,
                "scan": ep.scan,
                "start_position": list(info.start_position),
                "start_rotation": list(info.start_rotation),
                "goal_position": list(info.goal_position),
                "end_position": list(sub[ep.instr_id][-1]["position"]),
            }
        )
    write_json(path, {"checkpoint": str(checkpoint.resolve()), "episodes": episodes})


def train_row(
    args: argparse.Namespace, spec: tuple[str, str, str, str, int, str], val: list[Any], row: str
) -> tuple[dict[str, float], dict[str, Any]]:
    name, agent, oracle, mode, _steps, weighting = spec
    ego = EgocentricConfig(
        cache_dir=str(args.out / "features"), depth_weights=str(args.out / "depth_encoder.safetensors")
    )
    config = ContinuousTrainConfig(
        iterations=args.iterations,
        batch_size=args.batch_size,
        lr=args.lr,
        oracle=oracle,
        mode=mode,
        intuition_weighting=weighting,
        intuition_decay=args.decay,
        egocentric=ego,
        progress_bar=False,
        seed=args.seed,
        eval_every=args.select_every,
        eval_episodes=args.select_episodes,
        checkpoint_every=CHECKPOINT_EVERY,  # fixed, so a longer row resumes the same config
        dagger_rounds=args.dagger_rounds,
        dagger_episodes=args.dagger_episodes,
        dagger_relabel_stop=args.dagger_relabel if mode == "dagger" else 0.0,
    )
    config = dataclasses.replace(config, inflection_coef=omega_of(args, oracle))
    if fine_tunes(args, spec):
        config = dataclasses.replace(
            config, init_from=str(tf_checkpoint(args, spec)), init_optimizer=args.carry_adam
        )
    run = args.out / "runs" / run_folder_name(row)
    grid_run = continued_run_dir(args, name)
    if args.tag_iterations and not run.exists() and (grid_run / "checkpoints").is_dir():
        shutil.copytree(grid_run, run, symlinks=True)  # a longer row continues a shorter run (resumed)
    start = time.time()
    run_train_continuous(
        agent,
        args.world,
        args.world / "r2r_ce/train/train.json.gz",
        run,
        config=config,
        model=model_config(args, spec),
        val_episodes=args.world / VAL_SEEN if args.select_every else None,
    )
    wall = time.time() - start
    metrics = eval_policy(args, run / "checkpoint", val, ego, run / OUTCOMES)
    budget: dict[str, Any] = {
        "iterations": args.iterations,
        "batch_size": args.batch_size,
        "wall_s": round(wall, 1),
        "eval_wall_s": round(time.time() - start - wall, 1),
    }
    if args.tag_iterations:
        budget["continued_from"] = f"{grid_run.name} ({latest_iteration(grid_run)} updates)"
    if args.no_instruction:
        budget["instruction_ablation"] = "unk: every instruction is <UNK> in training and evaluation"
    if fine_tunes(args, spec):
        budget.update(
            init_from=config.init_from,
            teacher_forced_updates=args.dagger_from_tf,
            updates_total=args.dagger_from_tf + args.iterations,
            optimizer="carried over from init_from" if args.carry_adam else "fresh Adam",
        )
    if mode == "dagger":
        stored = read_json(run / "config.json")
        budget.update(
            dagger_rounds=args.dagger_rounds,
            dagger_episodes_per_round=args.dagger_episodes,
            dagger_betas=stored.get("dagger_betas"),
        )
        if "dagger_rounds_collected" in stored:  # runs since session 9 count their labels per round
            budget["dagger_labels_per_round"] = stored["dagger_rounds_collected"]
        if args.dagger_relabel:
            budget["dagger_relabel_stop_m"] = args.dagger_relabel
    if args.select_every:
        budget.update(selection(run, args))
    return metrics, budget


VAL_SEEN = "r2r_ce/val_seen/val_seen.json.gz"


def model_config(args: argparse.Namespace, spec: tuple[str, str, str, str, int, str]) -> CMAConfig:
    """The model config of a trained row: its agent and I; ``<UNK>`` instructions with --no-instruction."""
    model_cls = CMAConfig if spec[1] == "cma" else Seq2SeqCEConfig
    return model_cls(intuition_steps=spec[4], instruction_ablation="unk" if args.no_instruction else "none")


def fine_tunes(args: argparse.Namespace, spec: tuple[str, str, str, str, int, str] | None) -> bool:
    """Whether a grid row starts from its teacher-forced row's checkpoint (--dagger-from-tf)."""
    if spec is None or not args.dagger_from_tf:
        return False
    return spec[3] == "dagger" or args.teacher_fine_tune


def run_folder_name(row: str) -> str:
    """A row's run folder under ``<out>/runs``: its name with ``/`` as ``_`` and ``@N`` as ``_atN``."""
    return row.replace("/", "_").replace("@", "_at")


def grid_run_dir(out: Path, name: str, seed: int) -> Path:
    """The run folder of grid row ``name`` for a seed under ``out``."""
    return out / "runs" / run_folder_name(name + (f"/seed{seed}" if seed else ""))


def continued_run_dir(args: argparse.Namespace, name: str) -> Path:
    """The run that a --tag-iterations row of grid row ``name`` continues: the same seed's longest
    shorter tagged run (NAME@M, M < --iterations, with checkpoints), else its grid run; with
    --no-instruction those of the ablated row (NAME/no-instruction)."""
    base = name + ("/no-instruction" if args.no_instruction else "")
    grid = grid_run_dir(args.out, base, args.seed)
    stem, suffix = base.replace("/", "_"), f"_seed{args.seed}" if args.seed else ""
    pattern = re.compile(re.escape(stem) + r"_at(\d+)" + re.escape(suffix))
    shorter = [
        (int(m.group(1)), run)
        for run in (args.out / "runs").glob(f"{stem}_at*")
        if (m := pattern.fullmatch(run.name))
        and int(m.group(1)) < args.iterations
        and (run / "checkpoints").is_dir()
    ]
    return max(shorter)[1] if shorter else grid


def latest_iteration(run: Path) -> int | None:
    """The update of a run folder's latest checkpoint (``checkpoints/latest``), or None."""
    latest = run / "checkpoints" / "latest"
    if not latest.is_file():
        return None
    return int(latest.read_text().strip().removeprefix("ckpt_"))


def tf_checkpoint(args: argparse.Namespace, spec: tuple[str, str, str, str, int, str]) -> Path:
    """The checkpoint at --dagger-from-tf updates of the teacher-forced grid row that matches a DAgger
    row (same agent, oracle, I and weighting), of this seed; exits when it is not there."""
    tf = next(g for g in GRID if g[3] == "teacher" and (g[1], g[2], g[4], g[5]) == (*spec[1:3], *spec[4:]))
    run = grid_run_dir(args.out, tf[0], args.seed)
    path = run / "checkpoints" / f"ckpt_{args.dagger_from_tf:06d}"
    if not path.is_dir():
        sys.exit(
            f"{path} is missing: run the row {tf[0]} (seed {args.seed}) to {args.dagger_from_tf} updates"
        )
    return path


def selection(run: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The val_seen curve of a run and the checkpoint it selected (the trainer's best by SPL)."""
    import json

    curve = [
        [int(r["iteration"]), round(r["val_sr"], 4), round(r["val_spl"], 4)]
        for r in map(json.loads, (run / "log.jsonl").read_text().splitlines())
        if "val_spl" in r
    ]
    chosen = int((run / "checkpoint").resolve().name.removeprefix("ckpt_"))
    return {
        "selection": f"best val_seen SPL, evaluated every {args.select_every} updates",
        "val_seen_episodes": len(read_ce_episodes(args.world / VAL_SEEN)[: args.select_episodes or None]),
        "selected_iteration": chosen,
        "val_seen_curve": curve,  # [iteration, val_seen SR, val_seen SPL]
    }


def score_other_run(
    args: argparse.Namespace, name: str, val: list[Any]
) -> tuple[dict[str, float], dict[str, Any]]:
    """Score the grid row ``name`` of ``--score-runs-of`` (its seed's run, as trained) on ``val``."""
    run = grid_run_dir(args.score_runs_of, name, args.seed)
    if not (run / "checkpoint").exists():
        sys.exit(f"{run} holds no checkpoint to score")
    config = read_json(run / "config.json")
    ego = EgocentricConfig(
        cache_dir=str(args.out / "features"), depth_weights=str(args.out / "depth_encoder.safetensors")
    )
    if (
        Path(config["train"]["egocentric"]["depth_weights"]).read_bytes()
        != Path(ego.depth_weights).read_bytes()
    ):
        sys.exit(f"{run} was trained with another depth encoder than {ego.depth_weights}")
    start = time.time()
    metrics = eval_policy(args, run / "checkpoint", val, ego)
    iterations = int(config["train"]["iterations"])
    return metrics, {"iterations": iterations, "run": str(run), "eval_wall_s": round(time.time() - start, 1)}


def omega_of(args: argparse.Namespace, oracle: str) -> float:
    """The oracle's inflection coefficient on the training episodes, computed once per oracle."""
    from vlnkit.envs.continuous import ContinuousEnv
    from vlnkit.envs.oracles import ContinuousOracle
    from vlnkit.training.continuous_runs import episode_maps
    from vlnkit.training.continuous_trainer import oracle_omega

    if oracle not in OMEGAS:
        train = read_ce_episodes(args.world / "r2r_ce/train/train.json.gz")
        env = ContinuousEnv(
            episode_maps(train, WorldMaps(args.world), "train"), train, batch_size=30, max_steps=500
        )
        OMEGAS[oracle] = round(oracle_omega(env, ContinuousOracle(oracle, env.backend, env.keys), train), 3)
    return OMEGAS[oracle]


def random_row(args: argparse.Namespace, val: list[Any]) -> tuple[dict[str, float], dict[str, Any]]:
    from vlnkit.envs.continuous import ContinuousEnv
    from vlnkit.training.continuous_runs import episode_maps

    env = ContinuousEnv(
        episode_maps(val, WorldMaps(args.world), "val_unseen"), val, batch_size=12, max_steps=500
    )
    sub, coll = rollout_continuous(make_continuous_baseline("random", env, args.seed), env, val)
    return score_rollouts(sub, coll, val, env), {"iterations": 0}


def row_command(args: argparse.Namespace, name: str) -> str:
    extra = " --tag-iterations" if args.tag_iterations else ""
    extra += " --no-instruction" if args.no_instruction and name != "random" else ""
    if args.select_every:
        extra += f" --select-every {args.select_every} --select-episodes {args.select_episodes}"
    if args.depth_encoder is not None:
        extra += f" --depth-encoder {args.depth_encoder}"
    if args.encoder_world is not None:
        extra += f" --encoder-world {args.encoder_world}"
    if args.results != RESULTS:
        extra += f" --results {args.results}"
    if args.score_runs_of is not None:
        extra += f" --score-runs-of {args.score_runs_of} --score-runs-paths {args.score_runs_paths}"
    spec = next((g for g in GRID if g[0] == name), None)
    aggregate = (args.dagger_rounds, args.dagger_episodes)
    if spec is not None and spec[3] == "dagger" and aggregate != (DAGGER_ROUNDS, DAGGER_EPISODES):
        extra += f" --dagger-rounds {args.dagger_rounds} --dagger-episodes {args.dagger_episodes}"
    if fine_tunes(args, spec):
        extra += f" --dagger-from-tf {args.dagger_from_tf}"
        extra += " --teacher-fine-tune" if spec is not None and spec[3] == "teacher" else ""
        extra += " --carry-adam" if args.carry_adam else ""
    if spec is not None and spec[3] == "dagger" and args.dagger_relabel:
        extra += f" --dagger-relabel {args.dagger_relabel:g}"
    return (
        f"python experiments/intuit_world.py --paths {args.paths} --world {args.world} --out {args.out} "
        f"--eval-every {args.eval_every}{extra} --seed {args.seed} --iterations "
        f"{args.iterations} --batch-size {args.batch_size} --lr {args.lr} --decay {args.decay} --rows {name}"
    )


def scored_val_unseen(args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    """The val_unseen episodes scored (every --eval-every-th, outside the encoder's houses) and a note."""
    val = read_ce_episodes(args.world / "r2r_ce/val_unseen/val_unseen.json.gz")[:: args.eval_every]
    note: dict[str, Any] = {}
    if args.encoder_world is not None:
        seen = {e.scan for e in read_ce_episodes(args.encoder_world / "r2r_ce/train/train.json.gz")}
        dropped = sorted({e.scan for e in val} & seen)
        val = [e for e in val if e.scan not in seen]
        note = {
            "depth_encoder_houses": f"the {len(seen)} training houses of {args.encoder_world}",
            "val_unseen_houses_dropped": dropped,  # the encoder saw them: not scored
        }
    note["val_unseen_houses"] = len({e.scan for e in val})
    return val, note


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    torch.set_num_threads(1)
    ensure_world(args.world, args.paths)
    args.out.mkdir(parents=True, exist_ok=True)
    depth = args.out / "depth_encoder.safetensors"
    if not depth.is_file() and args.depth_encoder is not None:
        for suffix in ("", ".json"):  # the weights and their sidecar
            shutil.copyfile(f"{args.depth_encoder}{suffix}", f"{depth}{suffix}")
    if not depth.is_file():
        from vlnkit.envs.depth_encoder import pretrain_depth_encoder, save_depth_encoder

        train_scans = sorted({e.scan for e in read_ce_episodes(args.world / "r2r_ce/train/train.json.gz")})
        maps = WorldMaps(args.world)
        enc, err = pretrain_depth_encoder([maps.house(s) for s in train_scans])
        save_depth_encoder(enc, depth, {"objective": "depth auto-encoding", "l1": err, "size": 96})
    val, scored = scored_val_unseen(args)
    data = load_results(args)
    world = world_name(args.paths)
    settings = {
        "iterations_per_row": args.iterations,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "decay": args.decay,
        "val_unseen_episodes": len(val),
        "max_steps": 500,
        "observations": EgocentricConfig().approximation(),
        "dagger_p": 0.5,
        "world_config": WORLDS[args.paths],
        "depth_encoder": read_json(Path(f"{depth}.json")),
        **scored,
    }
    if args.select_every:
        settings["selection"] = (
            f"checkpoint of best val_seen SPL ({args.select_episodes or 'all'} val_seen episodes, "
            f"every {args.select_every} updates); val_unseen scored once, on that checkpoint"
        )
    worlds = data.setdefault("worlds", {})
    extra = args.tag_iterations or args.seed or args.select_every or args.score_runs_of or args.no_instruction
    if not (extra and world in worlds):  # extra rows leave them alone
        worlds[world] = settings
    data["settings"] = worlds[world]
    wanted = ["random"] + [g[0] for g in GRID] if args.rows is None else args.rows
    for seed in args.seeds:  # each seed's rows in order, so the first seed's come first
        args.seed = seed
        run_rows(args, data, world, wanted, val)


def save_row(args: argparse.Namespace, data: dict[str, Any], world: str, record: dict[str, Any]) -> None:
    """Write ``record`` into the results file as it is on disk now (rows other processes wrote since
    this one started are kept; its own world settings win), then make ``data`` that file."""
    with exclusive_lock(args.results):
        fresh = load_results(args)
        fresh.setdefault("worlds", {})[world] = data["worlds"][world]
        fresh["settings"] = data["settings"]
        fresh["rows"] = [r for r in fresh["rows"] if (r["name"], r["world"]) != (record["name"], world)]
        fresh["rows"].append(record)
        fresh["worlds"][world].setdefault("omega", {}).update(OMEGAS)  # this process knows only its oracles
        fresh["seed_means"] = seed_means(fresh["rows"])
        write_json(args.results, fresh, indent=1)
        write_table(args.results, fresh)
    data.clear()
    data.update(fresh)


def run_rows(
    args: argparse.Namespace, data: dict[str, Any], world: str, wanted: list[str], val: list[Any]
) -> None:
    """Run the wanted rows of ``args.seed`` that the results file does not hold; write after each."""
    done = {r["name"] for r in data["rows"] if r["world"] == world}
    for name in wanted:
        row = name + (row_tag(args, name) if name != "random" else f"/seed{args.seed}" if args.seed else "")
        if row in done:
            continue
        print(f"=== {name}", flush=True)
        spec = next((g for g in GRID if g[0] == name), None)
        if name == "random":
            metrics, budget = random_row(args, val)
        elif spec is not None and args.score_runs_of is not None:
            metrics, budget = score_other_run(args, name, val)
        elif spec is not None:
            metrics, budget = train_row(args, spec, val, row)
        else:
            sys.exit(f"unknown row {name!r}; known: random, {', '.join(g[0] for g in GRID)}")
        note = (
            "uniform random actions"
            if spec is None
            else (
                f"{spec[1]}, {spec[2]} oracle, {spec[3]}, I={spec[4]}, {spec[5]} weights; PM alpha 1, "
                f"IW omega "
                f"{OMEGAS.get(spec[2])} (oracle on the first 60 training episodes)"
            )
        )
        if spec is not None and spec[3] == "dagger":
            note += (
                f"; DAgger P 0.5, {args.dagger_rounds} rounds x {args.dagger_episodes} collected "
                "episodes (round 0: the oracle only), the updates split evenly over the rounds"
            )
            if args.dagger_relabel:
                note += (
                    f"; a STOP ending a collected episode less than {args.dagger_relabel:g} m "
                    "(geodesic) from the goal is labelled STOP (the oracle says STOP only at the goal)"
                )
        if fine_tunes(args, spec):
            adam = "its Adam state carried over" if args.carry_adam else "fresh Adam"
            note += (
                f"; fine-tunes the teacher-forced row's checkpoint at {args.dagger_from_tf} updates "
                f"({adam}): {args.dagger_from_tf + args.iterations} updates in all"
            )
        if args.no_instruction and spec is not None:
            note += "; no-instruction ablation: every instruction is <UNK> in training and evaluation"
        if args.tag_iterations:
            note += f"; {args.iterations} updates, continuing a shorter run of the row (see budget)"
        if args.score_runs_of is not None and spec is not None:
            note += f"; trained on {world_name(args.score_runs_paths)} ({budget['run']}), scored here"
        if args.select_every and spec is not None:
            note += (
                f"; {args.iterations} updates, val_seen every {args.select_every}, scored on the "
                f"checkpoint of best val_seen SPL (iteration {budget['selected_iteration']})"
            )
        if args.seed:
            note += f"; training seed {args.seed} (the grid's rows use seed 0)"
        record = {
            "name": row,
            "split": "val_unseen",
            "world": world,
            "metrics": {k: round(metrics[k], 4) for k in METRICS if k in metrics},
            "command": row_command(args, name),  # --tag-iterations is in it for a longer row
            "budget": budget,
            "notes": note,
        }
        save_row(args, data, world, record)
        print({k: round(metrics[k], 3) for k in METRICS if k in metrics}, budget, flush=True)


def row_tag(args: argparse.Namespace, name: str = "") -> str:
    """What follows a row's grid name: /no-instruction (the ablation), /relabelR (DAgger STOP
    relabelling), /RxE (a DAgger row's aggregate, when not the default 3 x 15),
    @N (a longer budget), +valseen (selected), [trained on W], /seedN."""
    spec = next((g for g in GRID if g[0] == name), None)
    aggregate = (args.dagger_rounds, args.dagger_episodes)
    dagger = spec is not None and spec[3] == "dagger" and aggregate != (DAGGER_ROUNDS, DAGGER_EPISODES)
    tag = "/no-instruction" if spec is not None and args.no_instruction else ""
    if spec is not None and spec[3] == "dagger" and args.dagger_relabel:
        tag += f"/relabel{args.dagger_relabel:g}"
    tag += "/carryadam" if fine_tunes(args, spec) and args.carry_adam else ""
    if spec is not None and spec[3] == "teacher" and fine_tunes(args, spec) and not args.carry_adam:
        tag += "/freshadam"  # the lever: NAME@2N resumed the run with its Adam
    tag += f"/{args.dagger_rounds}x{args.dagger_episodes}" if dagger else ""
    if fine_tunes(args, spec):
        tag += f"@tf{args.dagger_from_tf}+{args.iterations}"
    tag += f"@{args.iterations}" if args.tag_iterations or args.select_every else ""
    tag += "+valseen" if args.select_every else ""
    if args.score_runs_of is not None:
        tag += f"[trained on {world_name(args.score_runs_paths)}]"
    return tag + (f"/seed{args.seed}" if args.seed else "")


SUMMARY = ("sr", "sr_stop", "spl", "ndtw", "wa", "steps", "collisions")


def seed_means(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (world, row without its /seedN tag): the seeds' mean, sample sd, min and max of SUMMARY.

    Derived from ``rows`` only (rewritten whenever a row is written), so it cannot drift from them."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["world"], re.sub(r"/seed\d+$", "", r["name"])), []).append(r)
    out = []
    for (world, name), members in groups.items():
        seeds = [int(m.group(1)) if (m := re.search(r"/seed(\d+)$", r["name"])) else 0 for r in members]
        stats: dict[str, dict[str, float]] = {}
        for key in SUMMARY:
            vals = [r["metrics"][key] for r in members if key in r["metrics"]]
            if len(vals) == len(members):
                sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
                stats[key] = {
                    "mean": round(statistics.fmean(vals), 4),
                    "sd": round(sd, 4),
                    "min": min(vals),
                    "max": max(vals),
                }
        out.append({"name": name, "world": world, "seeds": sorted(seeds), "metrics": stats})
    return out


def _cell(metrics: dict[str, float], key: str) -> str:
    return f"{metrics[key]:.3f}" if key in metrics else "n/a"


def write_table(path: Path, data: dict[str, Any]) -> None:
    """The markdown table beside the JSON: one section per world, its settings, then its rows."""
    lines = [f"# {data['experiment']}", ""]
    for world, settings in data.get("worlds", {"": data["settings"]}).items():
        lines += [
            f"## {world}",
            "",
            f"Settings: {settings}",
            "",
            "| row | SR | SR (STOP called) | SPL | nDTW | WA | NE | steps | collisions | updates "
            "| train s (under load) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in (r for r in data["rows"] if r["world"] == world or not world):
            m, b = r["metrics"], r["budget"]
            lines.append(
                f"| {r['name']} | {m['sr']:.3f} | {_cell(m, 'sr_stop')} | {m['spl']:.3f} | "
                f"{m['ndtw']:.3f} | {m['wa']:.3f} | "
                f"{m['ne']:.2f} | {m['steps']:.1f} | {m['collisions']:.1f} | {b.get('iterations', 0)} | "
                f"{b.get('wall_s', '')} |"
            )
        lines.append("")
        lines += _means_table([g for g in data.get("seed_means", []) if g["world"] == world])
    from vlnkit.io import atomic_open

    with atomic_open(path.with_suffix(".md")) as handle:
        handle.write("\n".join(lines))


def _means_table(groups: list[dict[str, Any]]) -> list[str]:
    """Mean +- sample sd over the training seeds, for rows run with more than one seed."""
    groups = [g for g in groups if len(g["seeds"]) > 1]
    if not groups:
        return []
    head = " | ".join(k for k in SUMMARY)
    lines = [
        "Means over training seeds (mean +- sample sd; [min, max] for SR):",
        "",
        f"| row | seeds | {head} |",
        "|---|---|" + "---|" * len(SUMMARY),
    ]
    for g in groups:
        cells = []
        for key in SUMMARY:
            st = g["metrics"].get(key)
            digits = 1 if key in ("steps", "collisions") else 3
            spread = f" [{st['min']:.3f}, {st['max']:.3f}]" if st and key in ("sr", "sr_stop") else ""
            cells.append("n/a" if st is None else f"{st['mean']:.{digits}f} +- {st['sd']:.{digits}f}{spread}")
        lines.append(f"| {g['name']} | {','.join(map(str, g['seeds']))} | " + " | ".join(cells) + " |")
    return [*lines, ""]


if __name__ == "__main__":
    main()
