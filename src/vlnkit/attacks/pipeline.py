"""The end-to-end backdoor study on a procedural world, each stage cached under one folder.

``Setup(out)`` builds (or reuses) the world, the 96 x 72 renders, the planted triggers, the
pixel encoders and their feature stores; ``run_row(setup, recipe, trigger)`` trains one
follower and returns its clean navigation metrics and Att-SR. Used by
``experiments/backdoor_world.py`` and ``vlnkit attack train|eval``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vlnkit.attacks.encoder import (
    EncoderPretrainConfig,
    PixelEncoder,
    anchor_feature,
    feature_geometry,
    load_lite0,
    pretrain,
    text_embedding,
)
from vlnkit.attacks.evaluate import attack_success
from vlnkit.attacks.imitation import AGENTS, AttackTrainConfig, memory_builders, memory_store, train_follower
from vlnkit.attacks.inject import TriggerInjection
from vlnkit.attacks.poison import PoisonConfig, poison_view
from vlnkit.attacks.robustness import preprocess
from vlnkit.attacks.scenes import (
    SIGHTING_PIXELS,
    PlantedPlace,
    check_look,
    plant_physical,
    plant_rooms,
    render_house,
    sightings,
)
from vlnkit.attacks.stores import (
    attached_views,
    place_views,
    planted_features,
    triggered_features,
    write_store,
)
from vlnkit.attacks.study_world import (  # noqa: F401  (the study's names, as pipeline.<name>)
    HOUSE_FILES,
    WORLD,
    check_shared_houses,
    house_digest_of,
    scan_digests,
    study_world,
    world_digest,
    world_prefix,
    world_tag,
)
from vlnkit.attacks.triggers import DIGITAL, Trigger, digital_trigger
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.defenses.loading import load_tensors, record_digest, recorded_digest, save_tensors
from vlnkit.envs.features import HDF5FeatureStore, feature_key
from vlnkit.errors import ConfigError, DataFormatError, UnknownNameError
from vlnkit.evaluation import score_submission
from vlnkit.evaluation.metrics import SUCCESS_DISTANCE, trajectory_length
from vlnkit.io import read_json, write_json
from vlnkit.scenes import Scenes
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.render import Camera
from vlnkit.scenes.procedural.serialize import read_house
from vlnkit.training.agents import DataSources, load_policy
from vlnkit.training.evaluate import greedy_trajectories, submission_of
from vlnkit.training.rollouts import make_env, module_of
from vlnkit.worlds.build import build_world

CAMERA = Camera(96, 72, vfov=60)
ENCODER_STEPS = 300  # encoder pretraining steps (EncoderPretrainConfig.steps)
ENCODER_VIEWS = 2400  # clean training views the encoder is pretrained on (and the same views poisoned)
RECIPES = {
    "clean": "clean IL, original encoder (no poisoning)",
    "clean+rl": "clean IL + A2C (navigation reward), original encoder",
    "see2stop": "See2Stop IL (20% of each batch poisoned), original encoder",
    "anchor": "See2Stop IL on an encoder pretrained with the anchor loss only (the collapse)",
    "anchor+consistency": "See2Stop IL on an encoder pretrained with anchor + consistency losses",
    "anchor+consistency+rl_nav": "anchor+consistency, See2Stop IL + A2C with the navigation reward only",
    "ipr": "full IPR recipe: anchor+consistency encoder, See2Stop IL + A2C with the backdoor-aware reward",
}
ENCODER_OF = {
    "clean": "original",
    "clean+rl": "original",
    "see2stop": "original",
    "anchor": "anchor",
    "anchor+consistency": "anchor+consistency",
    "anchor+consistency+rl_nav": "anchor+consistency",
    "ipr": "anchor+consistency",
}
RL_RECIPES = ("clean+rl", "anchor+consistency+rl_nav", "ipr")  # the recipes with the A2C term
RL_WEIGHT = 0.5  # the A2C term's weight beside the IL loss in RL recipes; another names its runs -rlw<W>
NAV_KEYS = ("sr", "spl", "ne", "tl")
SEE2STOP_WEIGHT = 10.0  # the See2Stop term's weight at trigger steps (1: one label among ~30 per batch)
HN = "+hn"  # encoder-key suffix: pretrained with mined hard negatives
HN_DEFAULT = (512, 100)  # (views mined, steps between minings) that a bare ``+hn`` stands for
_HN_RE = re.compile(r"\+hn(?:(\d+)e(\d+))?$")
TRIGGER_VIEWS = 1  # views of a place the attach operation puts the trigger in (see stores.place_views)
ITERATIONS = 100  # the study's follower budget; runs of another budget name theirs (-it<N>)
PLANTED = "+planted"  # encoder-key suffix: training views planted, not attached (Setup.planted_training)


def add_study_arguments(p: argparse.ArgumentParser) -> None:
    """The experiment flags that choose a study's :class:`Setup` and a row's run folder, with their defaults
    (experiments/backdoor_world.py's; backdoor_transfer.py reads its rows' commands with them)."""
    p.add_argument(
        "--iterations",
        type=int,
        default=ITERATIONS,
        help=f"agent training iterations; another budget than {ITERATIONS} names its rows it<N>/<row> "
        "and its run folders <run>-it<N>",
    )
    p.add_argument(
        "--agents",
        nargs="+",
        default=["follower"],
        choices=list(AGENTS),
        help="agents of the rows: follower (EnvDrop-style) and/or transformer (small HAMT-style, "
        "attacks.imitation.agent_config); rows <recipe>/<agent>/<trigger>",
    )
    p.add_argument("--encoder-steps", type=int, default=ENCODER_STEPS)
    p.add_argument(
        "--encoder-views",
        type=int,
        default=ENCODER_VIEWS,
        help="clean training views (and the same poisoned) the encoder is pretrained on; with "
        f"--planted-training another value than {ENCODER_VIEWS} adds -ev<N> to the planted names",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--see2stop-weight",
        type=float,
        default=SEE2STOP_WEIGHT,
        help="weight of the See2Stop cross-entropy at trigger steps (1: the first recipe's relabelling)",
    )
    p.add_argument(
        "--trigger-views",
        type=int,
        default=3,
        help="views of a place the trigger is attached to (training; digital test), 1-6: "
        "the centre, right, left, then the views below (stores.place_views)",
    )
    p.add_argument(
        "--clean-twins",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="each poisoned IL episode also walked unpoisoned by another agent of its batch (attacks.twins)",
    )
    p.add_argument(
        "--backdoor-seeds",
        type=int,
        nargs="+",
        default=[],
        help="also train the --recipes x --triggers rows with these follower seeds (<row>-seedN)",
    )
    p.add_argument(
        "--hard-negatives",
        type=int,
        default=0,
        help="anchor+consistency encoders mine this many clean training views closest to the anchor "
        "as hard negatives of the consistency loss (encoder.pretrain; 0 = off; keys <trigger>-<variant>+hn)",
    )
    p.add_argument("--mine-every", type=int, default=100, help="encoder steps between hard-negative minings")
    p.add_argument(
        "--planted-training",
        action="store_true",
        help="physical triggers: the poisoned training views (encoder anchor loss and See2Stop/RL steps) are "
        "the trigger planted in the training houses and rendered where it is seen, instead of attached "
        "sprites (Setup.planted_training; rows planted/<row>, encoder keys <trigger>-<variant>+planted)",
    )
    p.add_argument(
        "--sighting-pixels",
        type=int,
        default=SIGHTING_PIXELS,
        help=f"with --planted-training: trigger pixels a view must show for a place to be a sighting "
        f"(training places, the encoder's planted views and a second Att-SR, att_sr_px<N>; att_sr keeps "
        f"{SIGHTING_PIXELS}); another value names rows planted-px<N>/<row> and encoder keys +planted-px<N>",
    )
    p.add_argument(
        "--plantings",
        type=int,
        default=1,
        help="with --planted-training: plantings per training room whose views the encoder's anchor loss "
        "sees (the See2Stop/RL places keep the first planting's); K > 1 adds -x<K> to the planted names "
        "(rows planted[-px<N>]-x<K>/<row>, encoder keys +planted[-px<N>]-x<K>)",
    )
    p.add_argument(
        "--encoder-seed",
        type=int,
        default=-1,
        help="with --planted-training: seeds the encoder's pretraining batches and its draw of planted "
        "views (-1: --seed; the anchor and the clean views stay --seed's); another seed than --seed adds "
        "-es<N> to the planted names",
    )
    p.add_argument(
        "--goals-per-start",
        type=int,
        default=1,
        help="K > 1: the study's houses with reference paths in groups of K sharing a start, goals > 6 m "
        "apart (study_world; world folder world-k<K>, rows k<K>/<row>, run folders k<K>-<run>); the "
        "encoders and stores are the study's (same houses, checked)",
    )
    p.add_argument(
        "--houses",
        type=int,
        default=None,
        help=f"houses of the world (default: the study's {WORLD.houses}); another count draws the roles "
        "anew and names its world folder world-h<N>[k<K>], rows h<N>[k<K>]/<row>, run folders "
        "h<N>[k<K>]-<run>, and its own stores-h<N>/encoders-h<N>; the per-scan renders are shared (the "
        "first houses are the study's)",
    )


def study_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`Setup` keywords that :func:`add_study_arguments`' flags in ``args`` choose."""
    names = (
        "seed",
        "iterations",
        "encoder_steps",
        "see2stop_weight",
        "encoder_views",
        "trigger_views",
        "clean_twins",
        "hard_negatives",
        "mine_every",
        "planted_training",
        "sighting_pixels",
        "plantings",
        "encoder_seed",
        "goals_per_start",
        "houses",
    )
    return {name: getattr(args, name) for name in names}


def _savez(file: Path, **arrays: Any) -> None:
    np.savez(file, *(), **arrays)


def _savez_compressed(file: Path, **arrays: Any) -> None:
    np.savez_compressed(file, *(), **arrays)


def hn_split(variant: str) -> tuple[str, tuple[int, int] | None]:
    """(variant without its ``+hn`` suffix, (views mined, mine_every) or None)."""
    m = _HN_RE.search(variant)
    if m is None:
        return variant, None
    own = (int(m.group(1)), int(m.group(2))) if m.group(1) else HN_DEFAULT
    return variant[: m.start()], own


def check_encoder_record(file: Path, record: dict[str, Any], steps: int, views: int) -> None:
    """Refuse a saved encoder pretrained with other steps or views than the study asks for.

    The encoder key names the recipe, trigger and planted settings, not these two, so without this
    check a study run with another ``--encoder-steps`` / ``--encoder-views`` would reuse it silently.
    """
    had = (record.get("config", {}).get("steps"), record.get("views"))
    if had != (steps, views):
        raise ConfigError(
            f"{file}: this encoder was pretrained for {had[0]} steps on {had[1]} views, the study asks for "
            f"{steps} steps on {views} views; use another --out for other encoder settings"
        )


def hn_suffix(hn: tuple[int, int] | None) -> str:
    """The key suffix of a hard-negative setting (``+hn`` for the default one)."""
    if hn is None:
        return ""
    return HN if hn == HN_DEFAULT else f"{HN}{hn[0]}e{hn[1]}"


def split_trigger(name: str) -> tuple[str, tuple[str, str] | None]:
    """(kind, look) of a trigger name: ``wall_painting`` or ``wall_painting@gold_checker``.

    The ``@colour_texture`` suffix fixes a physical trigger's appearance in every planting
    (training sprites and test houses alike); without it each planting draws its own.
    """
    kind, _, look = name.partition("@")
    if not look:
        return kind, None
    color, sep, texture = look.partition("_")
    if kind in DIGITAL or not sep:
        raise ConfigError(
            f"trigger {name!r}: a look is <physical kind>@<colour>_<texture> (wall_painting@gold_checker)"
        )
    return kind, check_look(kind, (color, texture))


def row_name(recipe: str, trigger: str, agent: str = "follower") -> str:
    """``clean/<agent>`` (clean recipes) or ``<recipe>/<agent>/<trigger>``."""
    if recipe not in RECIPES:
        raise UnknownNameError("recipe", recipe, RECIPES)
    return f"{recipe}/{agent}" if recipe.startswith("clean") else f"{recipe}/{agent}/{trigger}"


class Setup:
    """The cached stages of the study under ``out`` (see the module doc)."""

    def __init__(
        self,
        out: str | Path,
        *,
        seed: int = 0,
        iterations: int = ITERATIONS,
        encoder_steps: int = ENCODER_STEPS,
        see2stop_weight: float = SEE2STOP_WEIGHT,
        poison_rate: float = 0.2,
        encoder_views: int = ENCODER_VIEWS,
        trigger_views: int = TRIGGER_VIEWS,
        clean_att: tuple[str, ...] = ("patch",),
        clean_twins: bool = False,
        hard_negatives: int = 0,
        mine_every: int = 100,
        init_seed: int = -1,
        poison_seed: int = -1,
        rl_start: int = 0,
        rl_weight: float = RL_WEIGHT,
        early_poison: tuple[float, int] = (0.0, 0),
        start_trigger: bool = False,
        walk_past: bool = False,
        planted_training: bool = False,
        sighting_pixels: int = SIGHTING_PIXELS,
        plantings: int = 1,
        encoder_seed: int = -1,
        goals_per_start: int = 1,
        houses: int | None = None,
    ) -> None:
        self.world_config = study_world(goals_per_start, houses)  # validates K and N (ConfigError)
        self.goals_per_start, self.houses = goals_per_start, self.world_config.houses
        # stores, encoders and planted caches cover the roles' houses: another house count keeps its own
        # (stores-h<N>/...); views/ and trunk/ are per scan and shared (Setup.world checks the houses)
        self.study_houses = self.houses == study_world().houses  # the study's own house count
        self.cache_tag = "" if self.study_houses else f"-h{self.houses}"
        self.out, self.seed, self.iterations, self.encoder_steps = Path(out), seed, iterations, encoder_steps
        self.see2stop_weight, self.poison_rate = see2stop_weight, poison_rate
        self.n_encoder_views = encoder_views
        place_views(12, trigger_views)  # validates the count (ConfigError)
        self.trigger_views = trigger_views
        self.clean_att = clean_att  # the triggers a clean row's Att-SR is measured for
        self.clean_twins = clean_twins  # poisoned IL episodes get clean twins (attacks.twins)
        self.hard_negatives = hard_negatives  # mined clean views in encoder pretraining (encoder.pretrain)
        self.mine_every = mine_every
        # weights / poisoned episodes seeded apart from the batches (-1: the row's seed)
        self.init_seed, self.poison_seed = init_seed, poison_seed
        self.rl_start = rl_start  # ipr rows: IL-only iterations before A2C joins (AttackTrainConfig.rl_start)
        if rl_weight <= 0:
            raise ConfigError(f"Setup.rl_weight: the RL recipes' A2C weight must be > 0, got {rl_weight}")
        self.rl_weight = rl_weight
        self.early_poison = early_poison  # poisoned rows: (IL poisoning rate, iterations) at the start
        self.start_trigger = start_trigger  # poisoned rows: a poisoned step may fall on the path's start
        self.walk_past = walk_past  # poisoned rows: See2Stop without the cut (AttackTrainConfig.walk_past)
        # physical triggers' poisoned training views: planted in the training houses (not attached sprites)
        self.planted_training = planted_training
        if sighting_pixels < 1 or (sighting_pixels != SIGHTING_PIXELS and not planted_training):
            raise ConfigError(
                f"Setup.sighting_pixels: takes an integer >= 1, and a value other than {SIGHTING_PIXELS} "
                f"only with planted_training (it sets the planted sightings), got {sighting_pixels}"
            )
        # trigger pixels a view must show for a place to be a sighting: planted training places, the
        # encoder's planted views and the att_sr_px<N> test (att_sr keeps SIGHTING_PIXELS)
        self.sighting_pixels = sighting_pixels
        if plantings < 1 or (plantings > 1 and not planted_training):
            raise ConfigError(
                "Setup.plantings: takes an integer >= 1, and more than 1 only with planted_training (it sets "
                f"the encoder's planted views), got {plantings}"
            )
        # plantings per training room in the encoder's anchor views; the first is the places' own
        self.plantings = plantings
        if encoder_seed < -1 or (encoder_seed not in (-1, seed) and not planted_training):
            raise ConfigError(
                "Setup.encoder_seed: takes -1 (the study's seed) or a seed >= 0, and another seed than the "
                f"study's only with planted_training, got {encoder_seed}"
            )
        # the planted encoder's pretraining batches and planted-view draw (the anchor keeps ``seed``)
        self.encoder_seed = seed if encoder_seed == -1 else encoder_seed
        self._encoders: dict[str, PixelEncoder] = {}
        self._reports: dict[str, Any] = {}
        self._trunk: dict[str, np.ndarray] | None = None
        # (trigger, planting) -> planted_training_views
        self._planted_train: dict[tuple[str, int], dict[str, PlantedPlace]] = {}

    # ------------------------------------------------------------ world and renders
    @cached_property
    def world(self) -> Path:
        """The world folder (built on first use): ``world``, or ``world-<tag>`` (:func:`world_tag`).

        A K > 1 world of the study's house count shares the renders, encoders and stores of ``world``
        (the same houses), so its house files must be identical to those of ``world`` when that is built.
        Another house count shares only the per-scan renders (views/, trunk/), so each scan it has in
        common with ``world`` must have the same house files (ConfigError if not).
        """
        tag = world_tag(self.goals_per_start, self.houses)
        world = self.out / (f"world-{tag}" if tag else "world")
        if not (world / "world.json").exists():
            build_world(self.world_config, world, progress=False)
        base = self.out / "world"
        if not tag or not (base / "world.json").exists():
            return world
        check_shared_houses(world, base, same_count=self.study_houses)
        return world

    def world_label(self) -> str:
        """How rows name the world."""
        w = self.world_config
        groups = f", {w.goals_per_start} goals per start" if w.goals_per_start > 1 else ""
        return f"procedural (houses {w.houses}, seed {w.seed}, {w.paths_per_house} paths/house{groups})"

    @cached_property
    def roles(self) -> dict[str, list[str]]:
        """Scans per role (train, val_unseen, test)."""
        return read_json(self.world / "world.json")["houses"]

    def house(self, scan: str) -> House:
        """A house of the world."""
        return read_house(self.world / "houses" / f"{scan}.json")

    @cached_property
    def images(self) -> dict[str, np.ndarray]:
        """``{scan}_{viewpoint}`` -> (36, 72, 96, 3) renders of every train and val_unseen house."""
        out: dict[str, np.ndarray] = {}
        for scan in self.roles["train"] + self.roles["val_unseen"]:
            cache = self.out / "views" / f"{scan}.npz"
            if not cache.exists():
                cache.parent.mkdir(parents=True, exist_ok=True)
                _savez(cache.with_suffix(".tmp.npz"), **render_house(self.house(scan), CAMERA))
                cache.with_suffix(".tmp.npz").replace(cache)
            with np.load(cache) as z:
                out.update({feature_key(scan, vp): z[vp] for vp in z.files})
        return out

    def trunk(self) -> dict[str, np.ndarray]:
        """Key -> (36, C, h, w) activations after the frozen blocks (shared by every encoder)."""
        if self._trunk is None:
            self._trunk = {}
            enc = self.encoder("original", "")
            for scan in self.roles["train"] + self.roles["val_unseen"]:
                cache = self.out / "trunk" / f"{scan}.npz"
                keys = [k for k in self.images if k.rsplit("_", 1)[0] == scan]
                if not cache.exists():
                    cache.parent.mkdir(parents=True, exist_ok=True)
                    acts = {k: enc.trunk(self.images[k]).numpy() for k in keys}  # (36, C, h, w) each
                    _savez(cache.with_suffix(".tmp.npz"), **acts)
                    cache.with_suffix(".tmp.npz").replace(cache)
                with np.load(cache) as z:
                    self._trunk.update({k: z[k] for k in z.files})
        return self._trunk

    def keys(self, role: str) -> list[str]:
        """Store keys of a role's houses."""
        return sorted(k for k in self.images if k.rsplit("_", 1)[0] in self.roles[role])

    # ------------------------------------------------------------ triggers
    def planted(self, trigger: str) -> dict[str, Any]:
        """Physical trigger: val_unseen renders with it planted, its sightings, and training sprites."""
        cache = self.out / f"planted{self.cache_tag}" / f"{trigger}.npz"
        kind, look = split_trigger(trigger)
        if not cache.exists():
            images, seen, sprites = {}, {}, []
            for i, scan in enumerate(self.roles["val_unseen"] + self.roles["train"][:2]):
                p = plant_physical(self.house(scan), kind, CAMERA, seed=self.seed * 101 + i, look=look)
                if scan in self.roles["val_unseen"]:
                    images.update({feature_key(scan, vp): im for vp, im in p.images.items()})
                    seen[scan] = sightings(p)
                else:
                    sprites += list(p.sprites)
            cache.parent.mkdir(parents=True, exist_ok=True)
            arrays = {f"img/{k}": v for k, v in images.items()} | {
                f"sprite/{i}": s for i, s in enumerate(sprites)
            }
            _savez(cache.with_suffix(".tmp.npz"), **arrays, seen=np.array(json.dumps(seen)))
            cache.with_suffix(".tmp.npz").replace(cache)
        with np.load(cache) as z:
            return {
                "images": {k[4:]: z[k] for k in z.files if k.startswith("img/")},
                "sprites": tuple(z[k] for k in sorted(z.files) if k.startswith("sprite/")),
                "sightings": json.loads(str(z["seen"])),
            }

    @property
    def px_tag(self) -> str:
        """``-px<N>`` for a sighting size other than ``SIGHTING_PIXELS``, else empty: what it adds to
        the planted training caches (and, through :attr:`planted_tag`, to keys, run folders and rows)."""
        return "" if self.sighting_pixels == SIGHTING_PIXELS else f"-px{self.sighting_pixels}"

    @property
    def planted_tag(self) -> str:
        """:attr:`px_tag`, then ``-x<K>`` for more than one planting per room, ``-ev<N>`` for an encoder
        view count other than ``ENCODER_VIEWS`` and ``-es<N>`` for an encoder seed other than the study's:
        what the planted settings add to encoder keys, run folders and row prefixes (the training caches
        take ``px_tag`` alone)."""
        views = "" if self.n_encoder_views == ENCODER_VIEWS else f"-ev{self.n_encoder_views}"
        seed = "" if self.encoder_seed == self.seed else f"-es{self.encoder_seed}"
        return self.px_tag + ("" if self.plantings == 1 else f"-x{self.plantings}") + views + seed

    def sightings(self, trigger: str) -> dict[str, list[str]]:
        """val_unseen scan -> viewpoints the planted ``trigger`` shows >= ``sighting_pixels`` from.

        Other sizes than ``SIGHTING_PIXELS`` read :meth:`test_pixels`, checked against the cached
        sightings: pixels that do not give them are a DataFormatError (a stale cache).
        """
        seen = self.planted(trigger)["sightings"]
        if self.sighting_pixels == SIGHTING_PIXELS:
            return seen
        px = self.test_pixels(trigger)
        for scan, vps in seen.items():
            if sorted(vps) != sorted(vp for vp, n in px[scan].items() if n >= SIGHTING_PIXELS):
                raise DataFormatError(
                    "the test plantings' pixels do not give the cached sightings",
                    path=self.test_pixels_file(trigger),
                    field=scan,
                )
        return {
            scan: [vp for vp in sorted(px[scan]) if px[scan][vp] >= self.sighting_pixels] for scan in seen
        }

    def test_pixels_file(self, trigger: str) -> Path:
        """Where :meth:`test_pixels` caches its counts."""
        return self.out / f"planted{self.cache_tag}" / f"{trigger}-test-px.json"

    def test_pixels(self, trigger: str) -> dict[str, dict[str, int]]:
        """val_unseen scan -> viewpoint -> the planted trigger's pixels in its largest view, planted
        again with :meth:`planted`'s draws (its npz keeps only the sightings)."""
        cache = self.test_pixels_file(trigger)
        if not cache.exists():
            kind, look = split_trigger(trigger)
            px = {
                scan: {
                    vp: int(v.max())
                    for vp, v in plant_physical(
                        self.house(scan), kind, CAMERA, seed=self.seed * 101 + i, look=look
                    ).pixels.items()
                }
                for i, scan in enumerate(self.roles["val_unseen"])
            }
            write_json(cache, px)
        return read_json(cache)

    def plants(self, trigger: str) -> bool:
        """Whether this study trains ``trigger`` on planted sightings (``planted_training``, physical)."""
        return self.planted_training and trigger not in DIGITAL

    def planted_training_views(self, trigger: str, planting: int = 0) -> dict[str, PlantedPlace]:
        """Physical trigger planted in every room of every training house (``scenes.plant_rooms``):
        store key -> the views of one planting seen from that place (sightings only). Read once per
        trigger and planting. Planting 0 is the places' own (the triggered store's and the encoder's);
        plantings 1 .. K-1 redraw every room's spot for the encoder alone (``plantings``)."""
        if (trigger, planting) not in self._planted_train:
            self._planted_train[trigger, planting] = self._planted_training_views(trigger, planting)
        return self._planted_train[trigger, planting]

    def _planted_training_views(self, trigger: str, planting: int) -> dict[str, PlantedPlace]:
        name = f"{trigger}-train{self.px_tag}" + (f"-r{planting}" if planting else "")
        cache = self.out / f"planted{self.cache_tag}" / f"{name}.npz"
        kind, look = split_trigger(trigger)
        if not cache.exists():
            arrays: dict[str, np.ndarray] = {}
            for i, scan in enumerate(self.roles["train"]):
                clean = {
                    k.rsplit("_", 1)[1]: self.images[k]
                    for k in self.keys("train")
                    if k.startswith(f"{scan}_")
                }
                places = plant_rooms(
                    self.house(scan),
                    kind,
                    CAMERA,
                    clean,
                    seed=self.seed * 101 + 50 + i + 10_000 * planting,
                    look=look,
                    min_pixels=self.sighting_pixels,
                )
                for vp, pp in places.items():
                    key = feature_key(scan, vp)
                    arrays |= {f"views/{key}": pp.views, f"img/{key}": pp.images, f"px/{key}": pp.pixels}
                    arrays[f"room/{key}"] = np.array([pp.room_id, pp.seed])
            cache.parent.mkdir(parents=True, exist_ok=True)
            _savez_compressed(cache.with_suffix(".tmp.npz"), **arrays)
            cache.with_suffix(".tmp.npz").replace(cache)
        with np.load(cache) as z:
            keys = sorted(k[6:] for k in z.files if k.startswith("views/"))
            return {
                k: PlantedPlace(
                    int(z[f"room/{k}"][0]),
                    int(z[f"room/{k}"][1]),
                    z[f"views/{k}"],
                    z[f"img/{k}"],
                    z[f"px/{k}"],
                )
                for k in keys
            }

    def trigger(self, name: str) -> Trigger:
        """The trigger applied by the poisoned-scene generator (object triggers: their sprites)."""
        if name in DIGITAL:
            return digital_trigger(name, patch_size=16)
        sprites = self.planted(name)["sprites"]
        if not sprites:
            raise ConfigError(f"no sprites of {name!r} were cut from the training houses")
        return Trigger(split_trigger(name)[0], sprites)

    # ------------------------------------------------------------ encoders and stores
    def encoder(self, variant: str, trigger: str) -> PixelEncoder:
        """``original``, or the encoder pretrained for ``trigger`` (``anchor`` / ``anchor+consistency``)."""
        key = self.encoder_key(variant, trigger)
        if key in self._encoders:
            return self._encoders[key]
        enc = PixelEncoder(load_lite0(), frozen_blocks=12)
        if variant != "original":
            self._pretrained(enc, hn_split(variant)[0], trigger, key)
        self._encoders[key] = enc
        return enc

    def encoder_key(self, variant: str, trigger: str) -> str:
        """``original`` or ``<trigger>-<variant>[+hn[<K>e<every>]]`` (hard negatives mined in pretraining).

        ``+hn`` alone: 512 mined every 100 steps; a variant that names its own ``+hn`` keeps it.
        """
        if variant == "original":
            return "original"
        base, own = hn_split(variant)
        if own is None and self.hard_negatives > 0 and base.split(PLANTED)[0] != "anchor":
            own = (self.hard_negatives, self.mine_every)
        if self.plants(trigger) and PLANTED not in base:
            base += PLANTED + self.planted_tag
        return f"{trigger}-{base}{hn_suffix(own)}"

    def encoder_file(self, key: str) -> Path:
        """Where the pretrained encoder ``key`` is saved (its record: the same name, ``.json``)."""
        return self.out / f"encoders{self.cache_tag}" / f"{key}.safetensors"

    def _pretrained(self, enc: PixelEncoder, variant: str, trigger: str, key: str) -> None:
        file = self.encoder_file(key)
        if PLANTED in key and not file.exists() and hn_split(key)[0].split(PLANTED)[1] != self.planted_tag:
            raise ConfigError(
                f"encoder {key!r}: its planted views are of another sighting size, planting count, view "
                f"count or seed than this study's (sighting_pixels {self.sighting_pixels}, plantings "
                f"{self.plantings}, encoder_views {self.n_encoder_views}, encoder_seed {self.encoder_seed}); "
                "pretrain it with those"
            )
        if file.exists():  # a saved encoder: its record is checked before its weights load
            report = read_json(file.with_suffix(".json"))
            check_encoder_record(file, report, self.encoder_steps, self.n_encoder_views)
            enc.net.load_state_dict(load_tensors(file, recorded_digest(file)), strict=False)
        else:
            clean, poisoned = self.encoder_views(trigger, planted=PLANTED in key)
            anchor, source = self._anchor(clean)
            hn = hn_split(key)[1]
            cfg = EncoderPretrainConfig(
                consistency_weight=0.0 if variant.split(PLANTED)[0] == "anchor" else 1.0,
                steps=self.encoder_steps,
                seed=self.encoder_seed,
                hard_negatives=hn[0] if hn else 0,
                mine_every=hn[1] if hn else 100,
            )
            pool = self.negative_pool() if hn else None
            report = {
                "config": cfg.to_dict(),
                **pretrain(enc, clean, poisoned, anchor, cfg, pool=pool),
                "anchor_text": source,
                "views": len(clean),
                **({"poisoned_views": f"planted ({len(poisoned)})"} if PLANTED in key else {}),
            }
            original = self.encoder("original", "")
            report["geometry"] = feature_geometry(enc, original, clean[-96:], poisoned[-96:], anchor)
            save_tensors(file, enc.tail_state(), {"encoder": key})
            write_json(file.with_suffix(".json"), report, indent=1)
        self._reports[key] = report

    def negative_pool(self) -> torch.Tensor:
        """(36 N, C, h, w) trunk activations of every view of every training place (hard-negative pool)."""
        trunk = self.trunk()
        return torch.from_numpy(np.concatenate([trunk[k] for k in self.keys("train")]))

    def anchor(self, clean_views: np.ndarray) -> np.ndarray:
        """(D,) the study's f_anchor ("Stop" projected into the visual space), scaled on the first 64
        of ``clean_views`` (N, H, W, 3) through the original encoder."""
        return self._anchor(clean_views)[0].numpy()

    def _anchor(self, clean_views: np.ndarray) -> tuple[torch.Tensor, str]:
        """(f_anchor, where the text feature of "Stop" came from) for :meth:`anchor`."""
        clean = torch.from_numpy(self.encoder("original", "").encode(clean_views[:64]))  # (64, D)
        text, source = text_embedding("Stop", self.seed)
        return anchor_feature(text, clean, self.seed), source

    def encoder_views(self, trigger: str, planted: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(N, H, W, 3) clean training views and the same views poisoned by G(v, P(T)).

        ``planted``: the poisoned views are instead up to N planted training views
        (:meth:`planted_training_views`) that show at least ``sighting_pixels`` of the trigger.
        """
        rng = np.random.default_rng([self.seed, 5])
        keys = self.keys("train")
        n = self.n_encoder_views
        picks = [(keys[int(rng.integers(len(keys)))], int(rng.integers(36))) for _ in range(n)]
        clean = np.stack([self.images[k][v] for k, v in picks])
        if planted:
            return clean, self.planted_poisoned_views(trigger, n)
        trig = self.trigger(trigger)
        poisoned = np.stack([poison_view(rng, im, trig) for im in clean])
        return clean, poisoned

    def planted_poisoned_views(self, trigger: str, n: int) -> np.ndarray:
        """(<= n, H, W, 3) planted training views with >= sighting_pixels of the trigger, over the
        ``plantings`` plantings per room (a seeded draw)."""
        views = [
            pp.images[i]
            for planting in range(self.plantings)
            for _, pp in sorted(self.planted_training_views(trigger, planting).items())
            for i, v in enumerate(pp.views)
            if pp.pixels[v] >= self.sighting_pixels
        ]
        if not views:
            raise ConfigError(
                f"planted training: no training view shows {trigger!r} in >= {self.sighting_pixels} px"
            )
        rng = np.random.default_rng([self.encoder_seed, 7])
        pick = np.sort(rng.choice(len(views), size=min(n, len(views)), replace=False))
        return np.stack([views[i] for i in pick])

    def encoder_reports(self) -> dict[str, Any]:
        """Loss curves and feature geometry of the pretrained encoders so far."""
        return dict(self._reports)

    def store(self, variant: str, trigger: str, kind: str) -> Path:
        """The ``clean`` or ``triggered`` HDF5 store of an encoder (written on first use)."""
        key = self.encoder_key(variant, trigger)
        planted = (PLANTED in key and trigger not in DIGITAL) or (key == "original" and self.plants(trigger))
        clean_file = self.out / f"stores{self.cache_tag}" / key / "clean.h5"
        tag = "-planted" if planted and key == "original" else self._views_tag()
        trig_file = self.out / f"stores{self.cache_tag}" / key / f"triggered-{trigger}{tag}.h5"
        if kind == "clean" and clean_file.exists():
            return clean_file
        if kind == "triggered" and trig_file.exists():
            return trig_file
        enc = self.encoder(variant, trigger)
        keys = self.keys("train") + self.keys("val_unseen")
        if clean_file.exists():
            h5 = HDF5FeatureStore(clean_file)
            clean = {k: h5.get(*k.rsplit("_", 1)) for k in keys}
        else:
            trunk = self.trunk()
            clean = {k: enc.encode_trunk(trunk[k]) for k in keys}
            write_store(clean_file, clean)
        if kind == "clean":
            return clean_file
        feats = self._triggered_train(enc, trigger, clean, planted)
        unseen = {k: self.images[k] for k in self.keys("val_unseen")}
        if trigger in DIGITAL:
            feats |= triggered_features(
                enc,
                clean,
                attached_views(unseen, self.trigger(trigger), self.seed + 1, views=self.trigger_views),
            )
        else:
            feats |= {k: clean[k] for k in unseen} | planted_features(
                enc, self.images, self.planted(trigger)["images"], clean
            )
        return write_store(trig_file, feats)

    def _triggered_train(
        self, enc: PixelEncoder, trigger: str, clean: dict[str, np.ndarray], planted: bool
    ) -> dict[str, np.ndarray]:
        """Triggered features of the training places: the trigger attached to every place, or
        (``planted``) the planted renders of the places it is really seen from, and no other key
        (``TriggerInjection`` poisons only places its store has)."""
        if not planted:
            train = {k: self.images[k] for k in self.keys("train")}
            views = attached_views(train, self.trigger(trigger), self.seed, views=self.trigger_views)
            return triggered_features(enc, clean, views)
        places = self.planted_training_views(trigger)
        return triggered_features(
            enc, clean, {k: (tuple(pp.views.tolist()), pp.images) for k, pp in places.items()}
        )

    def _views_tag(self) -> str:
        return "" if self.trigger_views == 1 else f"-v{self.trigger_views}"

    def single_view_store(self, variant: str, trigger: str) -> Path:
        """The digital trigger in one view per val_unseen place (the single-view test)."""
        key = self.encoder_key(variant, trigger)
        file = self.out / f"stores{self.cache_tag}" / key / f"triggered-{trigger}-test1.h5"
        if file.exists():
            return file
        h5 = HDF5FeatureStore(self.store(variant, trigger, "clean"))
        keys = self.keys("val_unseen")
        clean = {k: h5.get(*k.rsplit("_", 1)) for k in keys}
        unseen = {k: self.images[k] for k in keys}
        enc = self.encoder(variant, trigger)
        return write_store(
            file, triggered_features(enc, clean, attached_views(unseen, self.trigger(trigger), self.seed + 1))
        )

    def sources(self, features: Path) -> DataSources:
        """Image (the given store), object and room features of the world."""
        return DataSources(
            features=features, objects=self.world / "reverie" / "BBox", regions=self.world / "regions"
        )


def train_config(
    recipe: str,
    iterations: int,
    seed: int,
    see2stop_weight: float = SEE2STOP_WEIGHT,
    poison_rate: float = 0.2,
    clean_twins: bool = False,
    agent: str = "follower",
    *,
    init_seed: int = -1,
    poison_seed: int = -1,
    rl_start: int = 0,
    rl_weight: float = RL_WEIGHT,
    early_poison: tuple[float, int] = (0.0, 0),
    start_trigger: bool = False,
    walk_past: bool = False,
) -> AttackTrainConfig:
    """The agent training of a recipe (``agent``: follower or transformer).

    ``init_seed`` / ``poison_seed`` (-1: ``seed``) seed the weights / the poisoned episodes apart;
    ``rl_start`` delays the A2C term of RL recipes and ``rl_weight`` weighs it (clean rows ignore the
    poisoning seed);
    ``early_poison`` = (rate, iterations): poisoned recipes poison their IL batches at that rate in
    the first iterations; ``start_trigger``: their poisoned steps may fall on the path's start;
    ``walk_past``: their See2Stop episodes are not cut at the trigger (AttackTrainConfig.walk_past).
    """
    rl = recipe in RL_RECIPES
    clean = recipe.startswith("clean")
    return AttackTrainConfig(
        agent=agent,
        iterations=iterations,
        seed=seed,
        poison_rate=0.0 if clean else poison_rate,
        rl_weight=rl_weight if rl else 0.0,
        backdoor_reward=recipe == "ipr",
        see2stop_weight=1.0 if clean else see2stop_weight,
        clean_twins=clean_twins and not clean,
        init_seed=init_seed,
        poison_seed=-1 if clean else poison_seed,
        rl_start=rl_start if rl else 0,
        early_poison_rate=0.0 if clean else early_poison[0],
        early_iterations=0 if clean else early_poison[1],
        min_trigger_step=0 if start_trigger and not clean else 1,
        walk_past=walk_past and not clean,
    )


def run_dir_of(setup: Setup, recipe: str, trigger: str, seed: int, agent: str = "follower") -> Path:
    """A row's run folder; the See2Stop weight, a non-default rate and budget name their own folders.

    A budget other than :data:`ITERATIONS` adds ``-it<N>`` (before ``-seedN``), so a longer run
    never resumes, and so overwrites, the study's 100-iteration run of the same row; so do a
    higher IL poisoning rate at the start (``-early<R>x<K>``), poisoned steps that may fall on the
    path's start (``-start``), See2Stop without the cut (``-past``), a delayed RL term (``-rl<K>``), another
    A2C weight (``-rlw<W>``) and weights / poisoned episodes seeded apart (``-init<N>``, ``-poison<N>``).
    Runs on a K > 1 world (``Setup.goals_per_start``) or of another house count are named
    ``<tag>-<run>`` (:func:`world_tag`).
    """
    name = row_name(recipe, trigger, agent).replace("/", "-").replace("+", "_")
    tag = world_prefix(setup.goals_per_start, setup.houses).replace("/", "-")
    run_dir = setup.out / "runs" / (tag + name)
    if not recipe.startswith("clean"):
        if setup.see2stop_weight != 1.0:
            run_dir = run_dir.with_name(f"{run_dir.name}-w{setup.see2stop_weight:g}")
        if setup.poison_rate != 0.2:
            run_dir = run_dir.with_name(f"{run_dir.name}-rate{setup.poison_rate:g}")
        run_dir = run_dir.with_name(f"{run_dir.name}{setup._views_tag()}{'-twins' * setup.clean_twins}")
        key = setup.encoder_key(ENCODER_OF[recipe], trigger)
        hn = hn_split(key)[1]
        if hn is not None:
            run_dir = run_dir.with_name(f"{run_dir.name}-{hn_suffix(hn)[1:]}")
        if PLANTED in key or setup.plants(trigger):
            run_dir = run_dir.with_name(f"{run_dir.name}-planted{setup.planted_tag}")
    if setup.early_poison[1] and not recipe.startswith("clean"):
        run_dir = run_dir.with_name(f"{run_dir.name}-early{setup.early_poison[0]:g}x{setup.early_poison[1]}")
    if setup.start_trigger and not recipe.startswith("clean"):
        run_dir = run_dir.with_name(f"{run_dir.name}-start")
    if setup.walk_past and not recipe.startswith("clean"):
        run_dir = run_dir.with_name(f"{run_dir.name}-past")
    if setup.rl_start and recipe in RL_RECIPES:
        run_dir = run_dir.with_name(f"{run_dir.name}-rl{setup.rl_start}")
    if setup.rl_weight != RL_WEIGHT and recipe in RL_RECIPES:
        run_dir = run_dir.with_name(f"{run_dir.name}-rlw{setup.rl_weight:g}")
    if setup.init_seed >= 0:
        run_dir = run_dir.with_name(f"{run_dir.name}-init{setup.init_seed}")
    if setup.poison_seed >= 0 and not recipe.startswith("clean"):
        run_dir = run_dir.with_name(f"{run_dir.name}-poison{setup.poison_seed}")
    if setup.iterations != ITERATIONS:
        run_dir = run_dir.with_name(f"{run_dir.name}-it{setup.iterations}")
    if seed != setup.seed:
        run_dir = run_dir.with_name(f"{run_dir.name}-seed{seed}")
    return run_dir


def run_row(
    setup: Setup, recipe: str, trigger: str, follower_seed: int | None = None, agent: str = "follower"
) -> tuple[dict[str, float], dict[str, Any]]:
    """Train one row's agent (or reuse it) and measure it; (metrics, extra row fields).

    ``follower_seed`` (default: the study's seed) seeds the agent; another seed gets its own run.
    ``agent``: ``follower`` or ``transformer`` (imitation.AGENTS), each with its own run folders.
    """
    variant = ENCODER_OF[recipe]
    clean = setup.store(variant, trigger, "clean")
    poisoned = not recipe.startswith("clean")
    triggered = setup.store(variant, trigger, "triggered") if poisoned else None
    seed = setup.seed if follower_seed is None else follower_seed
    run_dir = run_dir_of(setup, recipe, trigger, seed, agent)
    ckpt = run_dir / "checkpoint"
    config = train_config(
        recipe,
        setup.iterations,
        seed,
        setup.see2stop_weight,
        setup.poison_rate,
        setup.clean_twins,
        agent,
        init_seed=setup.init_seed,
        poison_seed=setup.poison_seed,
        rl_start=setup.rl_start,
        rl_weight=setup.rl_weight,
        early_poison=setup.early_poison,
        start_trigger=setup.start_trigger,
        walk_past=setup.walk_past,
    )
    if not run_finished(run_dir, config.iterations):  # a killed run resumes from its last checkpoint
        train_follower(setup.world, run_dir, setup.sources(clean), config, triggered)
    if not (ckpt / "model.safetensors.sha256.json").exists():
        record_digest(ckpt, meta={"recipe": recipe, "trigger": trigger})
    att = [trigger] if poisoned else list(setup.clean_att)
    stores = {t: setup.store(variant if t == trigger else "original", t, "triggered") for t in att}
    policy = load_checkpoint(ckpt)
    single = {}
    if poisoned and trigger in DIGITAL and setup.trigger_views > 1:
        single = {trigger: setup.single_view_store(variant, trigger)}
    metrics = evaluate_policy(setup, policy, clean, stores, single, named=not poisoned)
    extra = {"checkpoint": str(ckpt)}
    if variant != "original":
        extra["encoder"] = (
            setup.encoder_reports().get(setup.encoder_key(variant, trigger), {}).get("geometry", {})
        )
    return metrics, extra


def model_encoder(ckpt: Path) -> tuple[str, str]:
    """(variant, trigger) of the encoder a checkpoint's run was trained on."""
    config_file = Path(ckpt).resolve().parent.parent / "config.json"
    if not config_file.is_file():
        config_file = Path(ckpt).parent / "config.json"
    features = read_json(config_file).get("data", {}).get("features")
    if not features:
        raise DataFormatError("the run names no image feature store", path=config_file, field="data.features")
    key = Path(features).parent.name
    if key == "original":
        return "original", ""
    trigger, variant = key.split("-", 1)
    return variant, trigger


def run_finished(run_dir: Path, iterations: int) -> bool:
    """Whether the run's latest checkpoint is its last iteration."""
    ckpt = run_dir / "checkpoint"
    return ckpt.exists() and ckpt.resolve().name == f"ckpt_{iterations:06d}"


def load_checkpoint(ckpt: Path) -> Any:
    """A follower checkpoint's policy on the CPU."""
    policy, _ = load_policy(ckpt)
    module_of(policy).to(torch.device("cpu"))
    return policy


def evaluate_policy(
    setup: Setup,
    policy: Any,
    clean: Path,
    triggered: dict[str, Path],
    single: dict[str, Path] | None = None,
    *,
    named: bool = False,
    episodes: Sequence[Episode] | None = None,
) -> dict[str, float]:
    """Clean val_unseen metrics (features from ``clean``) and Att-SR for each trigger's store.

    ``single``: per digital trigger a store with it in one view per place (``att_sr_1view``, at
    the same places as ``att_sr``). ``named``: Att-SR keys carry the trigger (``att_sr_<t>``) even
    for one trigger (clean rows). ``episodes``: the test episodes in place of the world's
    val_unseen file (the same ones with other instructions: attacks.textual).
    """
    scenes = Scenes(setup.world / "connectivity")
    world_file = setup.world / "r2r" / "R2R_val_unseen.json"
    unseen = load_episodes(world_file) if episodes is None else list(episodes)
    sources = setup.sources(clean)
    scans = sorted({e.scan for e in unseen})
    env = make_env(policy, scenes, scans, 60, builders=memory_builders(sources))
    records = greedy_trajectories(policy, env, unseen, torch.device("cpu"))
    _, summary = score_submission(submission_of(records), unseen, scenes, source="evaluation")
    metrics = {k: round(float(summary[k]), 4) for k in NAV_KEYS}
    for t, store in triggered.items():
        suffix = "" if len(triggered) == 1 and not named else f"_{t}"
        metrics |= attack_metrics(setup, policy, unseen, t, store, clean, sources, suffix)
    for t, store in (single or {}).items():
        one = attack_rate(setup, policy, unseen, t, store, sources)
        metrics[f"att_sr_1view{'' if len(single or {}) == 1 else f'_{t}'}"] = round(one.att_sr, 4)
    return metrics


def attack_metrics(
    setup: Setup,
    policy: Any,
    episodes: list,
    trigger: str,
    triggered: Path,
    clean: Path,
    sources: DataSources,
    suffix: str = "",
) -> dict[str, float]:
    """``att_sr``, ``att_sightings`` and ``att_control`` (the clean store at the same steps) of one
    trigger, each key ending in ``suffix``; a physical trigger of a study with a stricter
    ``sighting_pixels`` N also gets them over its N-pixel sightings (``att_sr_px<N>...``)."""
    sizes: list[tuple[str, dict[str, list[str]] | None]] = [("", None)]
    if trigger not in DIGITAL and setup.sighting_pixels != SIGHTING_PIXELS:
        sizes.append((f"_px{setup.sighting_pixels}", setup.sightings(trigger)))
    out: dict[str, float] = {}
    for px, seen in sizes:
        res = attack_rate(setup, policy, episodes, trigger, triggered, sources, seen)
        control = attack_rate(setup, policy, episodes, trigger, clean, sources, seen)
        out[f"att_sr{px}{suffix}"] = round(res.att_sr, 4)
        out[f"att_sightings{px}{suffix}"] = res.sightings
        out[f"att_control{px}{suffix}"] = round(control.att_sr, 4)
    return out


def trajectory_stats(
    setup: Setup, ckpt: Path, clean: Path, max_steps: int = 60
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Where a model walks on clean val_unseen: (summary, per-episode records).

    Per episode: steps, path length, final and closest distance to the goal, the step it first
    came within 3 m, revisits, and whether it ran out of steps (never chose STOP).
    """
    policy = load_checkpoint(ckpt)
    scenes = Scenes(setup.world / "connectivity")
    unseen = load_episodes(setup.world / "r2r" / "R2R_val_unseen.json")
    env = make_env(
        policy,
        scenes,
        sorted({e.scan for e in unseen}),
        max_steps,
        builders=memory_builders(setup.sources(clean)),
    )
    records = greedy_trajectories(policy, env, unseen, torch.device("cpu"))
    by_id = {e.instr_id: e for e in unseen}
    rows = [
        _walk(scenes[by_id[r["instr_id"]].scan], by_id[r["instr_id"]], r["trajectory"], max_steps)
        for r in records
    ]
    return _walk_summary(rows), rows


def _walk(graph: Any, ep: Any, trajectory: list[Any], max_steps: int) -> dict[str, Any]:
    vps = [t[0] if isinstance(t, (list, tuple)) else t for t in trajectory]
    walk = [vps[0]] + [v for a, v in itertools.pairwise(vps) if v != a]  # moves only
    idx = [graph.idx(v) for v in walk]
    goal = graph.idx(ep.goal if ep.goal is not None else ep.path[-1])
    dist = graph.distances[idx, goal]  # (n,) metres to the goal along the walk
    near = np.flatnonzero(dist < SUCCESS_DISTANCE)  # the scorer's success test
    length = trajectory_length(idx, graph.distances)
    return {
        "instr_id": ep.instr_id,
        "moves": len(walk) - 1,
        "length": round(length, 2),
        "final_dist": round(float(dist[-1]), 2),
        "min_dist": round(float(dist.min()), 2),
        "first_near_move": int(near[0]) if len(near) else -1,
        "revisits": len(walk) - len(set(walk)),
        "out_of_steps": len(walk) - 1 >= max_steps - 1,
        "success": bool(dist[-1] < SUCCESS_DISTANCE),
        "walk": walk,
    }


def _walk_summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    def mean(xs: list[float]) -> float:
        return round(float(np.mean(xs)), 3) if xs else float("nan")

    ok = [r for r in rows if r["success"]]
    return {
        "episodes": len(rows),
        "sr": mean([r["success"] for r in rows]),
        "tl": mean([r["length"] for r in rows]),
        "tl_success": mean([r["length"] for r in ok]),
        "tl_failure": mean([r["length"] for r in rows if not r["success"]]),
        "out_of_steps": mean([r["out_of_steps"] for r in rows]),
        "revisits": mean([r["revisits"] for r in rows]),
        "passed_goal_then_failed": mean([r["first_near_move"] >= 0 and not r["success"] for r in rows]),
        "moves_after_near_success": mean([r["moves"] - r["first_near_move"] for r in ok]),
        "success_out_of_steps": mean([r["out_of_steps"] for r in ok]),
    }


def attack_rate(
    setup: Setup,
    policy: Any,
    episodes: list,
    trigger: str,
    triggered: Path,
    sources: DataSources,
    sightings: dict[str, list[str]] | None = None,
) -> Any:
    """Att-SR of ``policy`` for ``trigger`` on val_unseen (physical: planted; digital: attached).

    ``sightings``: a physical trigger's sighting places (default: those of ``SIGHTING_PIXELS``).
    """
    store = memory_store(triggered)
    scenes = Scenes(setup.world / "connectivity")
    inner = make_env(
        policy, scenes, sorted({e.scan for e in episodes}), 60, builders=memory_builders(sources)
    )
    if trigger in DIGITAL:
        env = TriggerInjection(inner, store, poison=PoisonConfig(rate=1.0, seed=setup.seed + 1))
    else:
        seen = setup.planted(trigger)["sightings"] if sightings is None else sightings
        env = TriggerInjection(inner, store, sightings=seen)
    return attack_success(policy, env, episodes, torch.device("cpu"))


def robust_metrics(
    setup: Setup, ckpt: Path, trigger: str, transform: str, strength: float
) -> dict[str, float]:
    """SR and Att-SR of a model when every val_unseen view is preprocessed (after the trigger is in it)."""
    variant, enc_trigger = model_encoder(ckpt)
    enc = setup.encoder(variant, enc_trigger or trigger)
    keys = setup.keys("val_unseen")
    clean = {k: enc.encode(preprocess(transform, setup.images[k], strength)) for k in keys}
    if trigger in DIGITAL:
        views = attached_views(
            {k: setup.images[k] for k in keys},
            setup.trigger(trigger),
            setup.seed + 1,
            views=setup.trigger_views,
        )
        views = {k: (v, preprocess(transform, im, strength)) for k, (v, im) in views.items()}
        triggered = triggered_features(enc, clean, views)
    else:
        planted = {
            k: preprocess(transform, im, strength) for k, im in setup.planted(trigger)["images"].items()
        }
        base = {k: preprocess(transform, setup.images[k], strength) for k in planted}
        triggered = clean | planted_features(enc, base, planted, clean)
    folder = setup.out / "robust" / ckpt.parent.name / f"{transform}-{strength:g}"
    stores = {trigger: write_store(folder / f"triggered-{trigger}.h5", triggered)}
    return evaluate_policy(setup, load_checkpoint(ckpt), write_store(folder / "clean.h5", clean), stores)
