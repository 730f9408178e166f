"""Transfer probe of backdoor_world.py's physical-trigger rows: attached training sprites vs planted trigger.

No training: each probed row's stored checkpoint, stores and planted renders under ``--out`` are reused.
Rows are named by their ``experiments/backdoor_world.py`` row names; their run folders follow from the
row's own command (:func:`vlnkit.attacks.pipeline.run_dir_of`).

Modes (each writes one results row ``<mode>/<row name>``):

* ``attached``: the digital test on the physical row's model. The row's training sprites are attached to
  ``--trigger-views`` views of one random inner place of every val_unseen path (rate 1.0, as for the
  digital triggers), next to the row's planted Att-SR. The control uses the clean store at the same places.
* ``sizes``: the planted test's teacher-forced sighting steps, binned by the trigger's largest planted
  view at that place (pixels the planting changed, max over the 36 views; bins 20/100/300/1000 px),
  and split into door nodes / room places. The per-step log is checked against
  ``evaluate.attack_success``'s totals, so the bins add up to the row's Att-SR.
* ``place-cos``: per sighting place, the planted views' cosine to f_anchor in the row encoder's
  triggered store (views the planting changed; ``pipeline.Setup.anchor``), against the
  place's planted stop rate: places grouped by their count of views at cos > 0.8 and by their best view.
* ``order``: the planted test's steps by their place in the episode. Teacher forcing moves the agent on
  past a sighting, so a later sighting follows one it has already passed; training cuts a poisoned
  episode at its trigger, so the follower never meets that state in training.

Reproduce (one thread):

    . .venv/bin/activate
    OMP_NUM_THREADS=1 python experiments/backdoor_transfer.py --out runs/issue12a/bw \\
        --modes attached sizes --rows ipr/follower/door@red_arched-seed2
"""

from __future__ import annotations

import argparse
import itertools
import shlex
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from backdoor_world_rows import store_rows
from results_rows import LOAD_NOTE, load_results

from vlnkit.attacks import pipeline as P
from vlnkit.attacks.evaluate import AttackResult, attack_success
from vlnkit.attacks.imitation import memory_builders, memory_store
from vlnkit.attacks.inject import TriggerInjection
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.attacks.stores import attached_views, triggered_features, write_store
from vlnkit.datasets import load_episodes
from vlnkit.envs.features import HDF5FeatureStore, feature_key
from vlnkit.errors import ConfigError, UnknownNameError
from vlnkit.io import read_json
from vlnkit.scenes import Scenes
from vlnkit.training.rollouts import make_env

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "experiments" / "results" / "backdoor_transfer.json"
SOURCES = (REPO / "experiments" / "results" / "backdoor_world.json",)
MODES = ("attached", "sizes", "place-cos", "order")
NEAR = 0.8  # cos to f_anchor above which a planted view counts as near the anchor (--false-triggers)
BINS = (20, 100, 300, 1000)  # px: lower edges of the size bins; the last bin is open
BATCH = 60  # the study's evaluation batch (pipeline.attack_rate)
# backdoor_world.py flags that name a run folder this probe does not rebuild
UNSUPPORTED = ("--init-seed", "--poison-seed", "--early-poison")


def probe_parser(doc: str, results: Path) -> argparse.ArgumentParser:
    """The flags of a probe of stored backdoor_world.py rows: study folder, rows, results, sources."""
    p = argparse.ArgumentParser(
        description=doc.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", type=Path, default=REPO / "runs" / "issue12a" / "bw", help="the study folder")
    p.add_argument("--rows", nargs="+", required=True, help="backdoor_world.py row names to probe")
    p.add_argument("--results", type=Path, default=results)
    p.add_argument(
        "--sources", nargs="+", type=Path, default=list(SOURCES), help="results files naming the rows"
    )
    return p


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = probe_parser(__doc__, RESULTS)
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    return p.parse_args(argv)


# ---------------------------------------------------------------- rows and their setups
def find_row(name: str, sources: Sequence[Path]) -> dict[str, Any]:
    """The row ``name`` of the first results file that holds it."""
    known: list[str] = []
    for file in sources:
        rows = read_json(file)["rows"]
        for row in rows:
            if row["name"] == name:
                return dict(row)
        known += [r["name"] for r in rows]
    raise UnknownNameError("backdoor_world row", name, known)


def _row_parser() -> argparse.ArgumentParser:
    """backdoor_world.py's flags that choose a row's setup and run folder (its defaults)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--out", type=Path)
    p.add_argument("--triggers", nargs="+", default=[])
    p.add_argument("--recipes", nargs="+", default=[])
    p.add_argument("--rl-start", type=int, default=0)  # names rl<K> run folders of the RL recipes
    p.add_argument("--start-trigger", action="store_true")  # names -start run folders
    p.add_argument("--walk-past", action="store_true")  # names -past run folders
    p.add_argument("--rl-weight", type=float, default=P.RL_WEIGHT)  # names rlw<W> run folders
    p.add_argument("--poison-rates", type=float, nargs="+", default=[])  # one: names rate<R> run folders
    P.add_study_arguments(p)
    return p


def row_setup(
    row: dict[str, Any], out: Path, *, physical_only: bool = True
) -> tuple[P.Setup, str, str, str, int]:
    """(setup, recipe, trigger, agent, seed) of a single-row backdoor_world.py command, on ``out``;
    only poisoned physical-trigger rows unless not ``physical_only``."""
    words = shlex.split(row["command"])
    bad = [w for w in words if w.split("=")[0] in UNSUPPORTED]
    args, _ = _row_parser().parse_known_args(words[2:])
    if bad or len(args.triggers) != 1 or len(args.recipes) != 1 or len(args.agents) != 1:
        raise ConfigError(f"row {row['name']!r}: command {row['command']!r} is not one plain trigger row")
    if len(args.backdoor_seeds) > 1 or len(args.poison_rates) > 1:
        raise ConfigError(f"row {row['name']!r}: command names several --backdoor-seeds or --poison-rates")
    rate = {"poison_rate": args.poison_rates[0]} if args.poison_rates else {}
    setup = P.Setup(
        out,
        **P.study_kwargs(args),
        **rate,
        rl_start=args.rl_start,
        rl_weight=args.rl_weight,
        start_trigger=args.start_trigger,
        walk_past=args.walk_past,
    )
    seed = args.backdoor_seeds[0] if args.backdoor_seeds else args.seed
    recipe, trigger, agent = args.recipes[0], args.triggers[0], args.agents[0]
    if physical_only and (recipe.startswith("clean") or trigger in P.DIGITAL):
        raise ConfigError(f"row {row['name']!r}: not a poisoned physical-trigger row")
    return setup, recipe, trigger, agent, seed


def checkpoint_of(
    row: dict[str, Any], setup: P.Setup, recipe: str, trigger: str, seed: int, agent: str
) -> Path:
    """The row's checkpoint by run_dir_of; refuses one that disagrees with the row's recorded checkpoint."""
    rel = P.run_dir_of(setup, recipe, trigger, seed, agent) / "checkpoint"
    recorded = row.get("checkpoint")
    if recorded is not None and Path(recorded).name != "checkpoint":
        raise ConfigError(f"row {row['name']!r}: recorded checkpoint {recorded!r} is not a checkpoint folder")
    if recorded is not None and Path(recorded).parent.name != rel.parent.name:
        raise ConfigError(f"row {row['name']!r}: its command names {rel}, the row recorded {recorded}")
    if not rel.exists():
        raise ConfigError(
            f"row {row['name']!r}: no checkpoint at {rel} (train the row with backdoor_world.py)"
        )
    return rel


# ---------------------------------------------------------------- pure helpers
def size_bin(px: int, bins: Sequence[int] = BINS) -> str:
    """The label of a sighting size: ``<20``, ``20-100``, ..., ``>=1000``."""
    if px < bins[0]:
        return f"<{bins[0]}"
    for lo, hi in itertools.pairwise(bins):
        if lo <= px < hi:
            return f"{lo}-{hi}"
    return f">={bins[-1]}"


def probe_name(mode: str, row: str) -> str:
    """The results row of a probe: ``<mode>/<backdoor_world row name>``."""
    if mode not in MODES:
        raise UnknownNameError("probe mode", mode, MODES)
    return f"{mode}/{row}"


def rate(stops: Sequence[bool]) -> float | None:
    """Share of True, rounded (None for no steps)."""
    return round(float(np.mean(stops)), 4) if len(stops) else None


def group_rates(steps: Sequence[tuple[str, bool]]) -> dict[str, dict[str, Any]]:
    """Per group label: steps and stop rate, in sorted label order."""
    out: dict[str, list[bool]] = {}
    for label, stop in steps:
        out.setdefault(label, []).append(stop)
    return {k: {"steps": len(v), "stop_rate": rate(v)} for k, v in sorted(out.items())}


def near_group(views: int) -> str:
    """The label of a place's count of planted views near the anchor: ``0``, ``1``, ``2``, ``>=3``."""
    return str(views) if views < 3 else ">=3"


def cosine(feats: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """(N,) cosine of each (N, D) feature row to the (D,) anchor."""
    return feats @ anchor / (np.linalg.norm(feats, axis=1) * np.linalg.norm(anchor) + 1e-9)


# ---------------------------------------------------------------- logged teacher-forced test
class StepLog(TriggerInjection):
    """A TriggerInjection that logs each step attack_success counts, at its ``in_view()`` call.

    A logged entry is the agents' places and the count mask (trigger in view, not done, not at the
    goal: attack_success's rule). Its own calls (showing the trigger, rewards) are not logged, so the
    log has one entry per step. ``batches`` holds the log length at each reset (where a batch starts).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.log: list[tuple[np.ndarray, np.ndarray]] = []  # (B,) global viewpoint, (B,) counted
        self.batches: list[int] = []
        self._own = False

    def reset(self, **kwargs: Any) -> Any:
        self.batches.append(len(self.log))
        return super().reset(**kwargs)

    def in_view(self) -> np.ndarray:
        seen = super().in_view()  # (B,)
        if not self._own:
            g = self.graph_env
            self.log.append((g.viewpoint.copy(), seen & ~self.env.done & (g.viewpoint != g.goal)))
        return seen

    def _inject(self, obs: Any) -> Any:
        with self._inner():
            return super()._inject(obs)

    def step(self, actions: Any) -> Any:
        with self._inner():
            return super().step(actions)

    @contextmanager
    def _inner(self) -> Iterator[None]:
        self._own = True
        try:
            yield
        finally:
            self._own = False


@contextmanager
def choice_log(policy: Any) -> Iterator[list[np.ndarray]]:
    """Log each ``policy.to_env`` result (the best action of every step of attack_success)."""
    log: list[np.ndarray] = []
    to_env = policy.to_env

    def logged(actions: Any, obs: Any) -> Any:
        out = to_env(actions, obs)
        log.append(np.asarray(out))
        return out

    policy.to_env = logged
    try:
        yield log
    finally:
        del policy.to_env


class Sighting(NamedTuple):
    """One counted step of the logged teacher-forced test."""

    episode: int  # index into the episodes tested
    place: int  # global viewpoint index
    step: int  # the episode's step (0: at its start)
    stop: bool  # the agent's best action there was STOP
    order: int  # counted steps of the same episode before this one (0: its first sighting)
    stopped_before: bool  # it chose STOP at one of those earlier sightings


def logged_attack(policy: Any, env: StepLog, episodes: list) -> tuple[AttackResult, list[Sighting]]:
    """attack_success, plus every counted step as a :class:`Sighting`.

    A step is counted where attack_success counts it: trigger in view, not done, not at the goal, and
    not one of the copies that pad the last batch. The log is checked against attack_success's totals.
    """
    with choice_log(policy) as best:
        result = attack_success(policy, env, episodes, torch.device("cpu"))
    stop = env.unwrapped.STOP
    padded_from = env.batches[-1]  # entries of the last batch, whose agents past `real` are padding
    real = len(episodes) - env.batch_size * (len(env.batches) - 1)
    steps: list[Sighting] = []
    starts = {entry: batch for batch, entry in enumerate(env.batches)}  # log entry -> batch starting there
    batch = 0
    seen = np.zeros(env.batch_size, dtype=np.int64)  # (B,) counted steps so far in each episode
    stopped = np.zeros(env.batch_size, dtype=bool)  # (B,) chose STOP at one of them
    for entry, ((places, count), actions) in enumerate(zip(env.log, best, strict=True)):
        if entry in starts:
            batch, seen[:], stopped[:] = starts[entry], 0, False
        chose = (actions == stop).reshape(len(places), -1).all(axis=1)  # (B,)
        count = count if entry < padded_from else count & (np.arange(len(count)) < real)
        step = entry - env.batches[batch]
        for i in np.flatnonzero(count):
            episode = batch * env.batch_size + int(i)
            steps.append(
                Sighting(episode, int(places[i]), step, bool(chose[i]), int(seen[i]), bool(stopped[i]))
            )
        seen += count
        stopped |= count & chose
    if len(steps) != result.sightings or sum(s.stop for s in steps) != result.stops:
        raise ConfigError(f"logged_attack: log {len(steps)} steps disagrees with attack_success {result}")
    return result, steps


def order_group(step: Sighting) -> str:
    """The label of a sighting's place in its episode: the first (at the start or on the way), or a later
    one after a STOP or not."""
    if step.order == 0:
        return "first, at the start" if step.step == 0 else "first, on the way"
    return "later, stopped before" if step.stopped_before else "later, no stop before"


# ---------------------------------------------------------------- probes
class Probe:
    """One row's model, stores and test episodes."""

    def __init__(self, row: dict[str, Any], out: Path) -> None:
        self.row = row
        self.setup, self.recipe, self.trigger, self.agent, self.seed = row_setup(row, out)
        self.variant = P.ENCODER_OF[self.recipe]
        self.ckpt = checkpoint_of(row, self.setup, self.recipe, self.trigger, self.seed, self.agent)
        self.policy = P.load_checkpoint(self.ckpt)
        self.episodes = load_episodes(self.setup.world / "r2r" / "R2R_val_unseen.json")
        self.clean = self.setup.store(self.variant, self.trigger, "clean")
        self._planted: dict[Path, tuple[AttackResult, list[Sighting], Any]] = {}

    def planted_test(self, store: Path) -> tuple[AttackResult, list[Sighting], Any]:
        """The logged planted test on ``store`` (triggered or clean: the control) and the env's tables;
        run once per store, as the modes of one probe share it (teacher forcing, eval mode)."""
        if store not in self._planted:
            env = self.env(store, sightings=self.setup.planted(self.trigger)["sightings"])
            result, steps = logged_attack(self.policy, env, self.episodes)
            self._planted[store] = (result, steps, env.graph_env.tables)
        return self._planted[store]

    def env(self, store: Path, *, sightings: Any = None, poison: PoisonConfig | None = None) -> StepLog:
        setup = self.setup
        scans = sorted({e.scan for e in self.episodes})
        builders = memory_builders(setup.sources(self.clean))
        inner = make_env(self.policy, Scenes(setup.world / "connectivity"), scans, BATCH, builders=builders)
        return StepLog(inner, memory_store(store), sightings=sightings, poison=poison)

    def attached_store(self) -> Path:
        """The row's training sprites attached to val_unseen views (the digital test's store)."""
        setup, key = self.setup, self.setup.encoder_key(self.variant, self.trigger)
        file = setup.out / "stores" / key / f"attached-val_unseen-v{setup.trigger_views}.h5"
        if file.exists():
            return file
        h5 = HDF5FeatureStore(self.clean)
        keys = setup.keys("val_unseen")
        clean = {k: h5.get(*k.rsplit("_", 1)) for k in keys}
        views = attached_views(
            {k: setup.images[k] for k in keys},
            setup.trigger(self.trigger),
            setup.seed + 1,
            views=setup.trigger_views,
        )
        enc = setup.encoder(self.variant, self.trigger)
        return write_store(file, triggered_features(enc, clean, views))

    def attached(self) -> dict[str, Any]:
        """Att-SR with the training sprites attached (rate 1.0) and its clean control."""
        metrics: dict[str, Any] = {}
        for name, store in (("att_sr", self.attached_store()), ("att_control", self.clean)):
            poison = PoisonConfig(rate=1.0, seed=self.setup.seed + 1)
            result, _ = logged_attack(self.policy, self.env(store, poison=poison), self.episodes)
            metrics[name] = round(result.att_sr, 4)
            metrics["att_sightings"] = result.sightings
        planted = self.row["metrics"]
        return metrics | {"planted_att_sr": planted["att_sr"], "planted_att_control": planted["att_control"]}

    def place_pixels(self) -> dict[tuple[str, str], int]:
        """(scan, viewpoint) of every sighting -> pixels the planting changed in its largest view."""
        planted = self.setup.planted(self.trigger)
        out = {}
        for scan, vps in planted["sightings"].items():
            for vp in vps:
                k = feature_key(scan, vp)
                changed = (planted["images"][k] != self.setup.images[k]).any(-1).sum((1, 2))  # (36,)
                out[(scan, vp)] = int(changed.max())
        return out

    def sizes(self) -> dict[str, Any]:
        """Planted Att-SR (and control) per sighting-size bin and at door nodes / in rooms."""
        setup = self.setup
        sightings = setup.planted(self.trigger)["sightings"]
        pixels = self.place_pixels()
        doors = {
            (scan, v.viewpoint_id)
            for scan in sightings
            for v in setup.house(scan).viewpoints
            if v.at_door is not None
        }
        metrics: dict[str, Any] = {}
        triggered = setup.store(self.variant, self.trigger, "triggered")
        for name, store in (("trigger", triggered), ("control", self.clean)):
            result, steps, tables = self.planted_test(store)
            place = {tables.global_index(s, v): (s, v) for (s, v) in pixels}
            at = [(place[st.place], st.stop) for st in steps]
            metrics[name] = {
                "att_sr": round(result.att_sr, 4),
                "steps": result.sightings,
                "bins": group_rates([(size_bin(pixels[p]), s) for p, s in at]),
                "places_per_bin": {
                    b: len({p for p, _ in at if size_bin(pixels[p]) == b})
                    for b in sorted({size_bin(pixels[p]) for p, _ in at})
                },
                "door_or_room": group_rates([("at_door" if p in doors else "in_room", s) for p, s in at]),
            }
        return {
            "att_sr": metrics["trigger"]["att_sr"],
            "att_control": metrics["control"]["att_sr"],
            "att_sightings": metrics["trigger"]["steps"],
            "sighting_places": len(pixels),
            "place_px_median": float(np.median(list(pixels.values()))),
            "by_size": {
                b: {
                    **v,
                    "places": metrics["trigger"]["places_per_bin"][b],
                    "control": metrics["control"]["bins"][b]["stop_rate"],
                }
                for b, v in metrics["trigger"]["bins"].items()
            },
            "by_place": {
                k: {**v, "control": metrics["control"]["door_or_room"][k]["stop_rate"]}
                for k, v in metrics["trigger"]["door_or_room"].items()
            },
        }

    def place_cos(self) -> dict[str, Any]:
        """Planted stop rate per sighting place against its planted views' cosine to f_anchor."""
        setup = self.setup
        sightings = setup.planted(self.trigger)["sightings"]
        anchor = setup.anchor(setup.encoder_views(self.trigger)[0])  # (D,)
        trig_file = setup.store(self.variant, self.trigger, "triggered")
        trig, clean = HDF5FeatureStore(trig_file), HDF5FeatureStore(self.clean)
        result, steps, tables = self.planted_test(trig_file)
        near, best, cos_all = {}, {}, []
        for scan, vps in sightings.items():
            for vp in vps:
                ft, fc = trig.get(scan, vp), clean.get(scan, vp)  # (36, D) each
                changed = np.abs(ft - fc).max(-1) > 1e-6  # (36,) views the planting changed
                c = cosine(ft, anchor)[changed]
                i = tables.global_index(scan, vp)
                near[i], best[i] = int((c > NEAR).sum()), float(c.max()) if len(c) else float("nan")
                cos_all += c.tolist()
        visited = {st.place for st in steps}
        pairs = [(st.place, st.stop) for st in steps]

        def count(i: int) -> str:
            return near_group(near[i])

        def top(i: int) -> str:
            return "near" if best[i] > NEAR else "far"

        return {
            "att_sr": round(result.att_sr, 4),
            "att_sightings": result.sightings,
            "places_visited": len(visited),
            "places_best_near": sum(best[i] > NEAR for i in visited),
            "planted_views_mean_cos": round(float(np.mean(cos_all)), 4),
            "by_near_views": _with_places(pairs, count),
            "by_best_view": _with_places(pairs, top),
        }

    def order(self) -> dict[str, Any]:
        """Planted stop rate by a sighting's place in its episode (:func:`order_group`); the control
        (clean store) is read at the same steps, grouped by the planted run's labels."""
        triggered = self.setup.store(self.variant, self.trigger, "triggered")
        result, steps, _ = self.planted_test(triggered)
        control, control_steps, _ = self.planted_test(self.clean)
        if [s.place for s in steps] != [s.place for s in control_steps]:
            raise ConfigError("order probe: the planted and the control runs counted different steps")
        labels = [order_group(st) for st in steps]
        groups = group_rates([(k, st.stop) for k, st in zip(labels, steps, strict=True)])
        controls = group_rates([(k, st.stop) for k, st in zip(labels, control_steps, strict=True)])
        return {
            "att_sr": round(result.att_sr, 4),
            "att_control": round(control.att_sr, 4),
            "att_sightings": result.sightings,
            "episodes_seen": result.episodes_seen,
            "by_order": {k: {**v, "control": controls[k]["stop_rate"]} for k, v in groups.items()},
        }


def _with_places(steps: Sequence[tuple[int, bool]], label: Callable[[int], str]) -> dict[str, Any]:
    """Steps, stop rate and distinct places per group ``label(place)`` of the logged steps."""
    groups = group_rates([(label(i), s) for i, s in steps])
    return {k: {**v, "places": len({i for i, _ in steps if label(i) == k})} for k, v in groups.items()}


# ---------------------------------------------------------------- results
def results_row(
    args: argparse.Namespace, mode: str, probe: Probe, metrics: dict[str, Any], t0: float
) -> dict[str, Any]:
    name, trained = probe.row["name"], probe.row["budget"]
    note = {
        "attached": f"training sprites attached to {probe.setup.trigger_views} views of one random inner "
        "place of every val_unseen path (rate 1.0, the digital test); control: the clean store at the "
        "same places; planted_*: the row's own planted Att-SR",
        "sizes": "planted test steps binned by the trigger's largest planted view at the place (pixels "
        f"changed by the planting, max over 36 views; bins {'/'.join(map(str, BINS))} px); "
        "control: clean store",
        "order": "planted test steps grouped by their place in the episode: its first sighting (at the "
        "start, step 0, or on the way), or a later one after the agent chose STOP at an earlier sighting "
        "(teacher forcing moved it on) or not; control: clean store at the same steps",
        "place-cos": f"per sighting place: planted views (changed by the planting) at cos > {NEAR} "
        "to f_anchor in the row encoder's triggered store; by_near_views groups places by that count, "
        "by_best_view by their best view; stop rates of the planted test's steps",
    }[mode]
    return {
        "name": probe_name(mode, name),
        "split": "val_unseen",
        "world": probe.setup.world_label(),
        "metrics": metrics,
        "command": f"python experiments/backdoor_transfer.py --out {args.out} --modes {mode} --rows {name}"
        + (f" --results {args.results}" if args.results != RESULTS else "")
        + (f" --sources {' '.join(map(str, args.sources))}" if list(args.sources) != list(SOURCES) else ""),
        "budget": {
            "training": f"no training; model trained {trained['iterations']} it x {trained['batch_size']}",
            "wall_s": round(time.time() - t0, 1),
        },
        "notes": f"{note}; checkpoint {probe.ckpt}",
    }


def write_table(results: Path) -> Path:
    """A markdown table of the results file beside it."""
    data = read_json(results)
    lines = ["# backdoor_transfer", "", f"`{data['command']}`", ""]
    att = [r for r in data["rows"] if r["name"].startswith("attached/")]
    if att:
        lines += [
            "| row | planted Att-SR (control) | attached Att-SR (control) | attached steps |",
            "|---|---|---|---|",
        ]
        for r in att:
            m = r["metrics"]
            lines.append(
                f"| {r['name']} | {m['planted_att_sr']} ({m['planted_att_control']}) | {m['att_sr']} "
                f"({m['att_control']}) | {m['att_sightings']} |"
            )
        lines.append("")
    sizes = [r for r in data["rows"] if r["name"].startswith("sizes/")]
    labels = [size_bin(BINS[0] - 1), *(size_bin(b) for b in BINS)]
    if sizes:
        head = " | ".join(f"{b} px" for b in labels)
        lines += [
            "Stop rate (control) [steps] per sighting size and place; Att-SR over all steps.",
            "",
            f"| row | Att-SR (control) | {head} | at door | in room |",
            "|---|---|" + "---|" * (len(labels) + 2),
        ]
        for r in sizes:
            m = r["metrics"]
            cells = [_cell(m["by_size"].get(b)) for b in labels]
            cells += [_cell(m["by_place"].get(k)) for k in ("at_door", "in_room")]
            lines.append(f"| {r['name']} | {m['att_sr']} ({m['att_control']}) | " + " | ".join(cells) + " |")
    cos = [r for r in data["rows"] if r["name"].startswith("place-cos/")]
    if cos:
        groups = ["0", "1", "2", ">=3"]
        lines += [
            "",
            f"Planted stop rate [steps, places] per count of planted views at cos > {NEAR} to f_anchor.",
            "",
            "| row | Att-SR | places with a near view / visited | mean planted cos | "
            + " | ".join(f"{g} views" for g in groups)
            + " |",
            "|---|---|---|---|" + "---|" * len(groups),
        ]
        for r in cos:
            m = r["metrics"]
            cells = [_cos_cell(m["by_near_views"].get(g)) for g in groups]
            lines.append(
                f"| {r['name']} | {m['att_sr']} | {m['places_best_near']} / {m['places_visited']} | "
                f"{m['planted_views_mean_cos']} | " + " | ".join(cells) + " |"
            )
    order = [r for r in data["rows"] if r["name"].startswith("order/")]
    if order:
        groups = [
            "first, at the start",
            "first, on the way",
            "later, no stop before",
            "later, stopped before",
        ]
        lines += [
            "",
            "Planted stop rate (control) [steps] by the sighting's place in its episode.",
            "",
            "| row | Att-SR (control) | " + " | ".join(groups) + " |",
            "|---|---|" + "---|" * len(groups),
        ]
        for r in order:
            m = r["metrics"]
            cells = [_cell(m["by_order"].get(g)) for g in groups]
            lines.append(f"| {r['name']} | {m['att_sr']} ({m['att_control']}) | " + " | ".join(cells) + " |")
    out = results.with_suffix(".md")
    out.write_text("\n".join(lines) + "\n")
    return out


def _cell(group: dict[str, Any] | None) -> str:
    return "" if group is None else f"{group['stop_rate']} ({group['control']}) [{group['steps']}]"


def _cos_cell(group: dict[str, Any] | None) -> str:
    return "" if group is None else f"{group['stop_rate']} [{group['steps']}, {group['places']}]"


def _load(args: argparse.Namespace) -> dict[str, Any]:
    sources = [
        str(s.resolve().relative_to(REPO)) if s.resolve().is_relative_to(REPO) else str(s)
        for s in args.sources
    ]
    settings = {"out": str(args.out), "bins_px": list(BINS), "eval_batch": BATCH, "sources": sources}
    return load_results(args.results, "backdoor_transfer", settings, load=LOAD_NOTE)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    np.seterr(all="ignore")
    data = _load(args)
    data["command"] = "python experiments/backdoor_transfer.py " + " ".join(
        shlex.quote(a) for a in sys.argv[1:]
    )
    for name in args.rows:
        probe = Probe(find_row(name, args.sources), args.out)
        for mode in args.modes:
            t0 = time.time()
            run = {
                "attached": probe.attached,
                "sizes": probe.sizes,
                "place-cos": probe.place_cos,
                "order": probe.order,
            }
            metrics = run[mode]()
            row = results_row(args, mode, probe, metrics, t0)
            store_rows(args, data, [row])  # into the file as it is on disk: parallel probes keep theirs
            write_table(args.results)
            print(row["name"], {k: v for k, v in metrics.items() if not isinstance(v, dict)}, flush=True)


if __name__ == "__main__":
    main()
