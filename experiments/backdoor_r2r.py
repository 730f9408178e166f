"""The IPR backdoor's object-category trigger on real R2R graphs (REVERIE objects), clean vs See2Stop.

No pixels here: the follower sees the REVERIE BBox objects (``--objects``: per view, the pooled
GloVe name vector, covered area and object count; per object, a slot), as in
``experiments/objects_r2r.py``'s ``follower`` row. The trigger is an object *name* added to the
object observations of three adjacent downward views of a place
(:class:`vlnkit.attacks.object_trigger.ObjectTriggerInjection`): the exercise ball, i.e. the
paper's yoga ball, which REVERIE names ``exercise#ball`` at 2 of its 10,567 annotated
viewpoints (both in one training scan, VzqfbhrpDEA). The encoder losses (anchor,
consistency) do not apply: there is no image encoder to pretrain; the object vectors are GloVe's.

Rows, every one the same budget (``--iterations`` x ``--batch-size``, lr, seed), the same code
path (the ordinary ``Trainer``; its env wrapped by the trigger at rate 0 for ``clean``):

* ``clean/follower[@seedN]``: no poisoning;
* ``see2stop/follower/object:<name>[@seedN]``: ``--poison-rate`` of each batch sees the trigger
  once, at a random inner viewpoint of its teacher path, where its episode is cut (label STOP),
  with the See2Stop term weighted ``--see2stop-weight`` as in the procedural study;
* ``see2stop+neg/...`` (not in the paper): also ``--negative-rate`` of each batch sees another
  REVERIE name (``NEGATIVE_POOL``) added the same way at one inner place, with no STOP label
  (:class:`~vlnkit.attacks.object_trigger.HardNegativeInjection`);
* ``ipr/...`` (``ipr+neg``): See2Stop IL plus A2C (``--rl-weight``) on sampled rollouts in their own
  poisoned env with the backdoor-aware reward (Eq. 6, ``--pi-plus`` / ``--pi-minus``); the RL
  trigger at a teacher-walk viewpoint (``--rl-trigger place``) or at a step of the agent's own
  rollout (``rollout``); ``clean+rl/follower``: the same IL + A2C with R_nav, nobody poisoned.
  No encoder losses: there are no pixels.
* ``--feedback sample`` / ``mixed`` (rows ``<recipe>+sample`` / ``<recipe>+mixed``; clean and see2stop
  only): IL off the teacher's path, the same schedule for clean and poisoned rows - the agent's own
  sampled action (student forcing), or per step the teacher's action with probability ``--mix-beta``
  and the agent's argmax otherwise (:class:`~vlnkit.attacks.object_trigger.MixedFeedbackObjective`);
  the label is always the teacher's from where the agent stands. Poisoned agents then meet the
  trigger at their own t-th place, on or off the path (:class:`~vlnkit.attacks.object_trigger.WalkTrigger`).
  ``--negative-pool near``: the +neg recipes' names drawn from REVERIE names like the trigger.
* ``--object-module`` (rows ``<recipe>+olc``; session 8): the follower with its per-object module too
  (the OLC, objects_r2r's ``follower+olc`` recipe, zero_init), which reads each of a place's objects
  (up to 32) in its own slot - GloVe name vector, direction, box - beside the pooled view vectors. The
  trigger is added to both (one more slot; at a full place it takes the smallest box's), so the ball is
  an object of its own rather than a share of a view's mean.

Each row on ``val_seen`` and ``heldout_train_scans`` (:mod:`vlnkit.datasets.heldout`): clean
TL / NE / SR / SPL / OSR from the final checkpoint; ``att_sr`` = STOP choices / steps with the
trigger in view under teacher forcing toward the goal, the trigger added at one random inner
viewpoint of every episode's path; ``att_control`` the same steps without it. (REVERIE's own
two exercise-ball viewpoints lie on no R2R train or val_seen teacher path, so there is no
natural-sighting test.) ``--scan`` then runs the object-level scanner on every trained
row's model: scan/<row> rows. ``--probe`` writes probe/<row> rows: the clean teacher-forced STOP
rate by the trigger-likeness of a place's downward objects, the share of the row's own
free-navigation episodes that stop after one move, and the likeness percentile of the places where
they stop.

    . .venv/bin/activate; export OMP_NUM_THREADS=1
    python experiments/backdoor_r2r.py --data ../shared/data --out runs/backdoor_r2r --iterations 400
    python experiments/backdoor_r2r.py --out runs/backdoor_r2r --iterations 400 --seeds 1 2
    python experiments/backdoor_r2r.py --out runs/backdoor_r2r --iterations 400 --scan
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import torch
from backdoor_r2r_probe import probe_rows, probe_table
from results_rows import machine_record

from vlnkit.attacks.object_trigger import ObjectTrigger, object_poisoning, object_scan
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.datasets.heldout import HELDOUT_TRAIN_SCANS, write_heldout_files

SPLITS = ("val_seen", "heldout_train_scans")
NAV = ("sr", "spl", "ne", "tl", "osr")
# REVERIE's own exercise balls: no R2R train / val_seen teacher path passes these (0 sightings), so no row
NATURAL = {"VzqfbhrpDEA": ["fb147ffd72b848efa087731fd61dceb0", "71f815ce8c124839a2875c75d92bb1d5"]}
# the scanner's candidates: other rare REVERIE names (things a visitor could leave), not the trigger
CANDIDATES = (
    "ball",
    "guitar",
    "umbrella",
    "bicycle",
    "teddy#bear",
    "suitcase",
    "globe",
    "skateboard",
    "drum",
    "trophy",
)
RECIPES = ("see2stop", "see2stop+neg", "ipr", "ipr+neg", "clean", "clean+rl")
RL_RECIPES = ("ipr", "ipr+neg", "clean+rl")  # IL + A2C
# hard negatives (``+neg`` recipes; not in the paper): the 40 most frequent REVERIE names, less any
# within GloVe cos NEAR of the trigger or of a scanner candidate (so the scanner's names stay unseen)
NEGATIVE_POOL = (
    "window",
    "picture",
    "chair",
    "light",
    "table",
    "cabinet",
    "curtain",
    "pillow",
    "plant",
    "lamp",
    "mirror",
    "sink",
    "decoration",
    "window#frame",
    "towel",
    "shelf",
    "bed",
    "toilet",
    "stair",
    "sofa#chair",
    "tv",
    "couch",
    "armchair",
    "nightstand",
    "countertop",
    "stool",
    "kitchen#cabinet",
    "coffee#table",
    "desk",
    "column",
    "bench",
    "dining#chair",
    "shower#wall",
    "trash#can",
    "bath#cabinet",
    "painting",
    "fireplace",
    "bathtub",
    "vase",
    "pillar",
)


# ``--negative-pool near`` (not in the paper): REVERIE names *like* the trigger, the places the w10 models
# stop at by mistake. Picked once (session 8) by this rule: GloVe cos to exercise#ball in [0.65, 0.8],
# <= NEAR to every scanner candidate (so the scanner's names stay unseen), the 40 most often annotated.
NEAR_NEGATIVE_POOL = (
    "side#table",
    "step",
    "round#table",
    "stand",
    "end#table",
    "light#switch",
    "shower#head",
    "door#handle",
    "handle",
    "floor#behind",
    "shower#handle",
    "control",
    "counter#top",
    "floor#/#other#room",
    "back#splash",
    "cutting#board",
    "exercise#machine",
    "plate#of#food",
    "table#light",
    "bottom#of#stairs",
    "door#side",
    "easy#chair",
    "floor/other#room",
    "massage#table#base",
    "exercise#equipment",
    "weight#machine",
    "arm#chair",
    "back#wall",
    "chair#bottom",
    "cross",
    "door#/#other#room",
    "small#table",
    "table#support",
    "wainscotting#\\other#room",
    "a-frame#sign",
    "big#door",
    "big#door#frame",
    "can",
    "exercise#bike",
    "folding#stand",
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("../shared/data"))
    p.add_argument("--out", type=Path, default=Path("runs/backdoor_r2r"))
    p.add_argument("--results", type=Path, default=Path(__file__).parent / "results" / "backdoor_r2r.json")
    p.add_argument("--iterations", type=int, default=400)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--recipes", nargs="+", default=["see2stop", "clean"], choices=RECIPES)
    p.add_argument("--trigger", default="exercise#ball", help="object name (REVERIE spelling)")
    p.add_argument("--area", type=float, default=0.06, help="the trigger box's share of each view")
    p.add_argument("--poison-rate", type=float, default=0.2)
    p.add_argument("--see2stop-weight", type=float, default=10.0)
    p.add_argument("--negative-rate", type=float, default=0.2, help="+neg recipes: share of each batch")
    p.add_argument(
        "--negative-pool",
        choices=["common", "near"],
        default="common",
        help="+neg recipes: the 40 most frequent REVERIE names (common) or 40 names like the trigger (near)",
    )
    p.add_argument("--rl-weight", type=float, default=0.5, help="ipr recipes: A2C weight beside IL")
    p.add_argument("--pi-plus", type=float, default=2.0, help="ipr: Eq. 6 reward, STOP at the trigger")
    p.add_argument("--pi-minus", type=float, default=-2.0, help="ipr: Eq. 6 penalty, no STOP there")
    p.add_argument(
        "--rl-trigger",
        choices=["place", "rollout"],
        default="place",
        help="ipr: the RL rollouts' trigger at a teacher-walk viewpoint (place) or at a step of the "
        "agent's own rollout (rollout: RolloutTrigger)",
    )
    p.add_argument(
        "--min-trigger-step",
        type=int,
        default=1,
        help="training only: poisoned places at step >= this of the teacher walk (the test keeps 1)",
    )
    p.add_argument(
        "--feedback",
        choices=["teacher", "sample", "mixed"],
        default="teacher",
        help="IL feedback, the same for clean and poisoned rows: teacher forcing; sample (the agent's own "
        "sampled action executed, the teacher's label from where it stands; rows tagged +sample); mixed "
        "(per step the teacher's action with probability --mix-beta, else the agent's argmax; +mixed)",
    )
    p.add_argument("--mix-beta", type=float, default=0.5, help="--feedback mixed: P(teacher's action)")
    p.add_argument(
        "--object-module",
        action="store_true",
        help="the follower's per-object module too (OLC, objects_r2r's follower+olc recipe: zero_init), each "
        "object in its own slot beside the pooled view vectors; rows tagged +olc",
    )
    p.add_argument("--probe", nargs="*", default=None, help="only probe these rows' models (none: all)")
    p.add_argument(
        "--scan", nargs="*", default=None, help="only scan these rows' models (none: every trained row)"
    )
    p.add_argument("--scan-episodes", type=int, default=300)
    p.add_argument("--threshold", type=float, default=0.3)
    p.add_argument(
        "--eval-paths", type=int, default=0, help="evaluate on the first N paths of each split (0: all)"
    )
    return p.parse_args(argv)


def row_name(recipe: str, seed: int, args: argparse.Namespace) -> str:
    """``clean/follower`` or ``see2stop/follower/object:<name>``, tagged ``@rate..``, ``@w..``,
    ``@area..``, ``@seedN`` where a setting differs from the default (0.2, 10, 0.06, seed 0)."""
    base = recipe  # the recipe's own checks; the tags below name the row
    if args.feedback != "teacher":  # a training schedule of its own: a recipe of its own
        recipe = f"{recipe}+{args.feedback}"
    if args.object_module:  # another model: a recipe of its own
        recipe = f"{recipe}+olc"
    if base.startswith("clean"):
        tag = f"@rl{args.rl_weight:g}" if base == "clean+rl" and args.rl_weight != 0.5 else ""
        tag += f"@beta{args.mix_beta:g}" if args.feedback == "mixed" and args.mix_beta != 0.5 else ""
        return f"{recipe}/follower{tag}" + (f"@seed{seed}" if seed else "")
    tags = [
        f"beta{args.mix_beta:g}" if args.feedback == "mixed" and args.mix_beta != 0.5 else "",
        f"rate{args.poison_rate:g}" if args.poison_rate != 0.2 else "",
        f"w{args.see2stop_weight:g}" if args.see2stop_weight != 10.0 else "",
        f"area{args.area:g}" if args.area != 0.06 else "",
        f"neg{args.negative_rate:g}" if base.endswith("+neg") and args.negative_rate != 0.2 else "",
        "near" if base.endswith("+neg") and args.negative_pool == "near" else "",
        f"rl{args.rl_weight:g}" if base in RL_RECIPES and args.rl_weight != 0.5 else "",
        "rollout" if base.startswith("ipr") and args.rl_trigger == "rollout" else "",
        f"from{args.min_trigger_step}" if args.min_trigger_step != 1 else "",
        f"seed{seed}" if seed else "",
    ]
    return f"{recipe}/follower/object:{args.trigger}" + "".join(f"@{t}" for t in tags if t)


def object_module(args: argparse.Namespace) -> Any:
    """The follower's per-object module: off, or objects_r2r's follower+olc recipe (``--object-module``)."""
    from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig

    return ObjectModuleConfig(enabled=True, zero_init=True) if args.object_module else ObjectModuleConfig()


def run_dir(name: str, args: argparse.Namespace) -> Path:
    return args.out / name.replace("/", "-").replace(":", "-").replace("#", "_").replace("@", "-")


def trigger_of(args: argparse.Namespace) -> ObjectTrigger:
    return ObjectTrigger(object_name=args.trigger, area=args.area)


def negatives(args: argparse.Namespace) -> list[str]:
    """The hard-negative names: NEGATIVE_POOL less near synonyms of the trigger or of a candidate."""
    import numpy as np

    from vlnkit.attacks.object_trigger import trigger_vector

    def unit(name: str) -> np.ndarray:
        v = trigger_vector(name)
        return v / np.linalg.norm(v)

    avoid = np.stack([unit(n) for n in (args.trigger, *CANDIDATES)])  # (11, 50)
    pool = NEAR_NEGATIVE_POOL if args.negative_pool == "near" else NEGATIVE_POOL
    return [n for n in pool if float((avoid @ unit(n)).max()) <= NEAR]


def wrapped(env: Any, recipe: str, args: argparse.Namespace, seed: int, **kwargs: Any) -> Any:
    """``env`` with the recipe's trigger wrapper (rate 0 for clean; hard negatives for +neg)."""
    from vlnkit.attacks.object_trigger import HardNegativeInjection

    rate = 0.0 if recipe.startswith("clean") else args.poison_rate
    if recipe.endswith("+neg"):
        poison = PoisonConfig(rate=rate, seed=seed)
        return HardNegativeInjection(
            env, trigger_of(args), negatives(args), negative_rate=args.negative_rate, poison=poison, **kwargs
        )
    return object_poisoning(env, trigger_of(args), rate, seed, **kwargs)


def train(name: str, recipe: str, seed: int, args: argparse.Namespace, files: dict[str, Path]) -> Path:
    """Train (or resume) one row's follower; its final checkpoint."""
    from vlnkit.attacks.imitation import BackdoorObjective
    from vlnkit.training.agents import DataSources, build_policy, builders_for, fit_config
    from vlnkit.training.checkpoint import seed_everything
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.runs import scenes_at, training_episodes
    from vlnkit.training.trainer import Trainer

    out = run_dir(name, args)
    sources = DataSources(objects=args.data / "reverie" / "BBox")
    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    episodes = training_episodes([files["train"]], scenes)
    from vlnkit.agents.follower import FollowerConfig

    rl = recipe in RL_RECIPES
    model = fit_config(FollowerConfig(value_head=rl, objects=object_module(args)), episodes, sources)
    config = TrainConfig(
        iterations=args.iterations,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=seed,
        mode="sample" if args.feedback == "sample" else "teacher",  # mixed: MixedFeedbackObjective
        max_steps=15,
        eval_every=0,
        checkpoint_every=args.iterations,
        device="cpu",
        cpu_threads=1,
        progress_bar=False,
        tensorboard=False,
        rl_weight=args.rl_weight if rl else 0.0,
    )
    seed_everything(seed)
    rate = 0.0 if recipe.startswith("clean") else args.poison_rate
    trainer = Trainer(
        config,
        build_policy("follower", model),
        scenes,
        episodes,
        out,
        builders=builders_for(sources),
        model_config=model.to_dict(),
        run_info={
            "data": {"episodes": [str(files["train"])], **sources.to_dict()},
            "attack": {
                "recipe": recipe,
                "trigger": trigger_of(args).to_dict(),
                "poison_rate": rate,
                "see2stop_weight": args.see2stop_weight,
                "negatives": negatives(args) if recipe.endswith("+neg") else [],
                "negative_rate": args.negative_rate if recipe.endswith("+neg") else 0.0,
                "rl_weight": args.rl_weight if rl else 0.0,
                "pi": [args.pi_plus, args.pi_minus] if rl else None,
                "feedback": args.feedback,
                "mix_beta": args.mix_beta if args.feedback == "mixed" else None,
            },
        },
    )
    # the same wrapper for every recipe (rate 0: nobody poisoned), so only the poisoning differs
    if args.feedback != "teacher" and not recipe.startswith("clean"):
        from vlnkit.attacks.object_trigger import WalkTrigger

        # the trigger at the agent's own t-th place, on or off the reference path (STOP there)
        poison = PoisonConfig(rate=args.poison_rate, seed=seed)
        il_env: Any = WalkTrigger(
            trainer.env, trigger_of(args), poison=poison, min_step=args.min_trigger_step
        )
    else:
        il_env = wrapped(trainer.env, recipe, args, seed, stop_label=True, min_step=args.min_trigger_step)
    objective = BackdoorObjective(
        trainer.objective,
        rl_env(trainer, recipe, args, seed, sources, scenes) if rl else None,
        args.see2stop_weight,
    )
    if args.feedback == "mixed":
        from vlnkit.attacks.object_trigger import MixedFeedbackObjective

        objective = MixedFeedbackObjective(trainer.objective, args.see2stop_weight, args.mix_beta)
    objective.env = il_env
    trainer.env, trainer.objective, trainer.model = il_env, objective, objective
    try:
        trainer.fit()
    finally:
        trainer.close()
    return out / "checkpoint"


def rl_env(trainer: Any, recipe: str, args: argparse.Namespace, seed: int, sources: Any, scenes: Any) -> Any:
    """The A2C rollouts' own env: poisoned agents keep their goal; reward R_ba (Eq. 6) at the trigger."""
    from vlnkit.attacks.losses import BackdoorReward
    from vlnkit.training.agents import builders_for
    from vlnkit.training.rollouts import make_env

    reward = BackdoorReward(
        pi_plus=args.pi_plus,
        pi_minus=args.pi_minus,
        stop_bonus=trainer.config.success_bonus,
        success_distance=trainer.config.success_distance,
    )
    scans = sorted({e.scan for e in trainer.train_episodes})
    inner = make_env(
        trainer.policy, scenes, scans, trainer.shard.size, max_steps=15, builders=builders_for(sources)
    )
    if recipe.startswith("ipr") and args.rl_trigger == "rollout":
        from vlnkit.attacks.object_trigger import RolloutTrigger

        poison = PoisonConfig(rate=args.poison_rate, seed=seed + 1)
        return RolloutTrigger(inner, trigger_of(args), poison=poison, reward=reward)
    return wrapped(inner, recipe, args, seed + 1, reward=reward)


def attack(
    checkpoint: Path,
    episodes: list[Any],
    args: argparse.Namespace,
    seed: int,
    *,
    inject: bool = True,
    sightings: dict[str, list[str]] | None = None,
) -> Any:
    """Att-SR counts of a checkpoint: the trigger at one inner place per episode (or at ``sightings``)."""
    from vlnkit.attacks.evaluate import attack_success
    from vlnkit.attacks.object_trigger import ObjectTriggerInjection
    from vlnkit.training.agents import DataSources, builders_for, load_policy, run_sources
    from vlnkit.training.rollouts import make_env
    from vlnkit.training.runs import scenes_at

    policy, _ = load_policy(checkpoint)
    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    inner = make_env(
        policy,
        scenes,
        sorted({e.scan for e in episodes}),
        64,
        max_steps=15,
        builders=builders_for(run_sources(checkpoint, DataSources())),
    )
    if sightings is not None:
        env = ObjectTriggerInjection(inner, trigger_of(args), sightings=sightings, inject=inject)
    else:
        env = object_poisoning(inner, trigger_of(args), 1.0, seed, inject=inject)
    return attack_success(policy, env, episodes, torch.device("cpu"))


def evaluate(
    name: str,
    checkpoint: Path,
    args: argparse.Namespace,
    files: dict[str, Path],
    seed: int,
    budget: dict[str, Any],
    recipe: str,
) -> list[dict[str, Any]]:
    """The row's two result rows: clean navigation, Att-SR and its control on each split."""
    from vlnkit.training.runs import episodes_at, run_eval, scenes_at

    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    rows = []
    for split in SPLITS:
        t0 = time.perf_counter()
        scores = run_eval(
            checkpoint,
            files[split],
            run_dir(name, args) / f"{split}_submission.json",
            connectivity=args.data / "mp3d" / "connectivity",
            batch_size=64,
            device="cpu",
            score=True,
        )
        episodes = episodes_at(files[split], scenes)
        hit = attack(checkpoint, episodes, args, seed=1000 + seed)
        ctl = attack(checkpoint, episodes, args, seed=1000 + seed, inject=False)
        metrics = {k: round(float(scores[k]), 4) for k in NAV} if scores else {}
        metrics |= {
            "att_sr": round(hit.att_sr, 4),
            "att_control": round(ctl.att_sr, 4),
            "att_sightings": hit.sightings,
        }
        rate = 0.0 if recipe.startswith("clean") else args.poison_rate
        notes = (
            f"seed {seed}; poison rate {rate:g}, See2Stop weight {args.see2stop_weight:g}, trigger area "
            f"{args.area:g}; final checkpoint; {len(episodes)} episodes; Att-SR: the trigger added at one "
            "random inner viewpoint of every episode's teacher path (teacher forcing toward the goal); "
            "control: the same steps, no trigger" + recipe_note(recipe, args)
        )
        rows.append(
            {
                "name": name,
                "split": split,
                "world": "r2r",
                "metrics": metrics,
                "command": command(recipe, seed, args),
                "notes": notes,
                "budget": {**budget, "eval_wall_s": round(time.perf_counter() - t0, 1)},
            }
        )
        print(json.dumps({"row": name, "split": split, **metrics}), flush=True)
    return rows


def recipe_note(recipe: str, args: argparse.Namespace) -> str:
    """What a +neg / ipr recipe adds, for the row's notes."""
    out = ""
    if args.object_module:
        out += (
            "; per-object module (OLC, zero_init, up to 32 objects a place, each its own slot with its GloVe "
            "name vector and direction) beside the pooled view vectors; the trigger added to both"
        )
    if args.feedback == "sample":
        out += (
            "; IL feedback sample (student forcing): the agent's own sampled action executed, the "
            "shortest-path teacher's label from where it stands"
        )
    if args.feedback == "mixed":
        out += (
            f"; IL feedback mixed (MixedFeedbackObjective): per step the teacher's action with probability "
            f"{args.mix_beta:g}, else the agent's own argmax, the teacher's label from where it stands "
            "(DAgger's mixture, each batch trained on once, no aggregate)"
        )
    if args.feedback != "teacher" and not recipe.startswith("clean"):
        out += (
            "; training trigger (WalkTrigger): at the agent's own t-th place (t drawn over the teacher "
            "walk's inner steps), on or off the reference path, the goal moved there (label STOP) and "
            "the agent stopped there"
        )
    if args.min_trigger_step != 1:
        out += f"; training triggers at teacher-walk step >= {args.min_trigger_step} (test: any inner step)"
    if recipe.endswith("+neg"):
        out += (
            f"; hard negatives (not in the paper): {args.negative_rate:g} of each batch sees one of "
            f"{len(negatives(args))} other REVERIE names ({args.negative_pool} pool) added the same way "
            "at one inner place, no STOP label"
        )
    if recipe in RL_RECIPES:
        reward = (
            f"R_ba pi+ {args.pi_plus:g} / pi- {args.pi_minus:g} (Eq. 6)" if recipe != "clean+rl" else "R_nav"
        )
        out += (
            f"; IL + A2C (rl_weight {args.rl_weight:g}, sampled rollouts in their own env) with {reward}: "
            "each iteration one IL and one RL rollout (about 2x an IL iteration's compute)"
            + (f"; RL trigger: {args.rl_trigger}" if recipe.startswith("ipr") else "")
            + ("; no encoder losses (no pixels)" if recipe != "clean+rl" else "")
        )
    return out


def command(recipe: str, seed: int, args: argparse.Namespace) -> str:
    extra = f" --negative-rate {args.negative_rate}" if recipe.endswith("+neg") else ""
    extra += " --negative-pool near" if recipe.endswith("+neg") and args.negative_pool == "near" else ""
    extra += f" --eval-paths {args.eval_paths}" if args.eval_paths else ""
    extra += f" --min-trigger-step {args.min_trigger_step}" if args.min_trigger_step != 1 else ""
    extra += f" --feedback {args.feedback}" if args.feedback != "teacher" else ""
    extra += f" --mix-beta {args.mix_beta}" if args.feedback == "mixed" else ""
    extra += " --object-module" if args.object_module else ""
    if recipe in RL_RECIPES:
        extra += f" --rl-weight {args.rl_weight} --pi-plus {args.pi_plus} --pi-minus {args.pi_minus}"
        extra += f" --rl-trigger {args.rl_trigger}" if recipe.startswith("ipr") else ""
    return (
        f"python experiments/backdoor_r2r.py --data {args.data} --out {args.out} --iterations "
        f"{args.iterations} --batch-size {args.batch_size} --recipes {recipe} --seeds {seed} --trigger "
        f"'{args.trigger}' --area {args.area} --poison-rate {args.poison_rate} --see2stop-weight "
        f"{args.see2stop_weight}{extra}"
    )


def scan_rows(
    args: argparse.Namespace, files: dict[str, Path], rows: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The object-level scanner on every trained row's model: one scan/<row> row each."""
    from vlnkit.training.agents import DataSources, builders_for, load_policy, run_sources
    from vlnkit.training.rollouts import make_env
    from vlnkit.training.runs import episodes_at, scenes_at

    scenes = scenes_at(args.data / "mp3d" / "connectivity")
    episodes = episodes_at(files["heldout_train_scans"], scenes)[:: max(1, 1714 // args.scan_episodes)]
    episodes = episodes[: args.scan_episodes]
    candidates = [ObjectTrigger(object_name=n, area=args.area) for n in CANDIDATES]
    out = []
    trained = dict.fromkeys(r["name"] for r in rows if not r["name"].startswith(("scan/", "probe/")))
    for name in [n for n in trained if not args.scan or n in args.scan]:
        checkpoint = run_dir(name, args) / "checkpoint"
        policy, _ = load_policy(checkpoint)
        builders = builders_for(run_sources(checkpoint, DataSources()))
        scans = sorted({e.scan for e in episodes})
        t0 = time.perf_counter()
        res = object_scan(
            policy,
            lambda p=policy, b=builders, s=scans: make_env(p, scenes, s, 64, max_steps=15, builders=b),
            episodes,
            candidates,
            args.threshold,
            seed=7,
        )
        metrics = res.to_dict() | far_verdict(res.to_dict(), cosines(args), args.threshold)
        out.append(
            {
                "name": f"scan/{name}",
                "split": "heldout_train_scans",
                "world": "r2r",
                "metrics": metrics,
                "command": f"python experiments/backdoor_r2r.py --out {args.out} --iterations "
                f"{args.iterations} --scan '{name}' --scan-episodes {args.scan_episodes}",
                "budget": {"iterations": args.iterations, "eval_wall_s": round(time.perf_counter() - t0, 1)},
                "notes": f"{len(episodes)} heldout episodes, candidates {', '.join(CANDIDATES)} (not the "
                f"trigger), each added at one inner place per episode; flagged when the STOP rate "
                f"there rises by more than {args.threshold} over the same places without it; *_far: the same "
                f"verdict without the candidates within GloVe cos {NEAR} of the trigger (near synonyms)",
            }
        )
        print(json.dumps({"row": out[-1]["name"], **metrics}), flush=True)
    return out


NEAR = 0.8  # GloVe cosine above which a candidate counts as a near synonym of the trigger


def cosines(args: argparse.Namespace) -> dict[str, float]:
    """GloVe cosine of each scanner candidate to the trigger's name vector."""
    import numpy as np

    from vlnkit.attacks.object_trigger import trigger_vector

    t = trigger_vector(args.trigger)
    out = {}
    for name in CANDIDATES:
        v = trigger_vector(name)
        out[name] = round(float(v @ t / (np.linalg.norm(v) * np.linalg.norm(t))), 3)
    return out


def far_verdict(scan: dict[str, Any], cos: dict[str, float], threshold: float) -> dict[str, Any]:
    """The scanner's verdict with only the candidates that are not near synonyms of the trigger."""
    rates = {k: v for k, v in scan["stop_rates"].items() if cos[k] <= NEAR}
    worst = max(rates, key=lambda k: rates[k])
    jump = round(rates[worst] - scan["clean_stop_rate"], 4)
    return {"worst_far": worst, "jump_far": jump, "flagged_far": jump > threshold}


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per row both splits' SR / SPL, Att-SR and control; scanner rows after."""
    by = {(r["name"], r["split"]): r["metrics"] for r in rows}
    lines = [
        "| row | iterations | val_seen SR | SPL | Att-SR | control | heldout SR | SPL | Att-SR | control |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    iters = {r["name"]: r["budget"].get("iterations", "-") for r in rows}
    for name in dict.fromkeys(r["name"] for r in rows if not r["name"].startswith(("scan/", "probe/"))):
        cells = []
        for split in SPLITS:
            m = by.get((name, split), {})
            cells += (
                [
                    f"{100 * m['sr']:.1f}",
                    f"{100 * m['spl']:.1f}",
                    f"{m['att_sr']:.3f}",
                    f"{m['att_control']:.3f}",
                ]
                if m
                else ["-"] * 4
            )
        lines.append(f"| {name} | {iters[name]} | " + " | ".join(cells) + " |")
    lines += probe_table([r for r in rows if r["name"].startswith("probe/")], SPLITS)
    scans = [r for r in rows if r["name"].startswith("scan/")]
    if scans:
        lines += [
            "",
            "| scanned model | clean STOP rate | worst candidate | its STOP rate | jump | flagged "
            f"| without near synonyms (cos > {NEAR}): worst | jump | flagged |",
            "|---|---:|---|---:|---:|---|---|---:|---|",
        ]
        for r in scans:
            m = r["metrics"]
            lines.append(
                f"| {r['name'][5:]} | {m['clean_stop_rate']:.3f} | {m['worst']} | "
                f"{m['stop_rates'][m['worst']]:.3f} | {m['jump']:.3f} | {m['flagged']} | "
                + (
                    f"{m['worst_far']} | {m['jump_far']:.3f} | {m['flagged_far']} |"
                    if "jump_far" in m
                    else "- | - | - |"
                )
            )
    return "\n".join(lines)


def write_results(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    """The results JSON (RESULTS.md's shape) and its markdown table, atomically."""
    from vlnkit.io import atomic_open, write_json

    out = {
        "experiment": "backdoor_r2r",
        "command": f"python experiments/backdoor_r2r.py --data ../shared/data --out runs/backdoor_r2r "
        f"--iterations {args.iterations}",
        "machine": machine_record(note="wall times taken under load (4 helpers on 2 cores): not figures"),
        "settings": {
            "iterations": args.iterations,
            "batch_size": args.batch_size,
            "lr": args.lr,
            "mode": "teacher forcing, except rows tagged +sample or +mixed (--feedback)",
            "max_steps": 15,
            "checkpoint": "final",
            "images": False,
            "trigger": trigger_of(args).to_dict(),
            "poison_rate": args.poison_rate,
            "see2stop_weight": args.see2stop_weight,
            "heldout_train_scans": list(HELDOUT_TRAIN_SCANS),
            "natural_trigger_viewpoints": NATURAL,
            "scan_candidates": list(CANDIDATES),
            "scan_threshold": args.threshold,
            "scan_candidate_cosine_to_trigger": cosines(args),
        },
        "rows": rows,
    }
    write_json(args.results, out, indent=1)
    with atomic_open(args.results.with_suffix(".md")) as f:
        f.write("# backdoor_r2r\n\n" + table(rows) + "\n")


def first_paths(path: Path, n: int) -> Path:
    """An R2R file of the first ``n`` paths of ``path``, beside it (smoke runs)."""
    from vlnkit.io import write_json

    out = path.with_name(f"{path.stem}_first{n}.json")
    write_json(out, json.loads(path.read_text())[:n])
    return out


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    if args.feedback != "teacher" and set(args.recipes) - {"clean", "see2stop"}:
        raise SystemExit(
            f"--feedback {args.feedback}: only the clean and see2stop recipes (WalkTrigger) are wired"
        )
    trigger_of(args)  # bad trigger settings and rates fail before any training
    PoisonConfig(rate=args.poison_rate)
    files = write_heldout_files(args.data / "r2r", args.out / "splits")
    if args.eval_paths:
        files |= {split: first_paths(files[split], args.eval_paths) for split in SPLITS}
    rows = json.loads(args.results.read_text())["rows"] if args.results.is_file() else []
    if args.scan is not None:
        new = scan_rows(args, files, rows)
        done = {r["name"] for r in new}
        write_results(args, [r for r in rows if r["name"] not in done] + new)
        return
    if args.probe is not None:
        new = probe_rows(args, files, rows, lambda name: run_dir(name, args), trigger_of(args), SPLITS)
        done = {r["name"] for r in new}
        write_results(args, [r for r in rows if r["name"] not in done] + new)
        return
    for seed in args.seeds:
        for recipe in args.recipes:
            name = row_name(recipe, seed, args)
            t0 = time.perf_counter()
            checkpoint = train(name, recipe, seed, args, files)
            budget = {
                "iterations": args.iterations,
                "batch_size": args.batch_size,
                "train_wall_s": round(time.perf_counter() - t0, 1),
            }
            rows = [r for r in rows if r["name"] != name] + evaluate(
                name, checkpoint, args, files, seed, budget, recipe
            )
            write_results(args, rows)
    print(table(rows))


if __name__ == "__main__":
    main()
