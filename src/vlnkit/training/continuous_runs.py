"""``vlnkit train cma`` / ``vlnkit eval`` for continuous policies, as library calls.

:func:`run_train_continuous` reads R2R-CE episodes (``{split}.json.gz``, the ``_gt`` file when
beside it) on a built procedural world, checks every episode before anything trains (its scan
has an occupancy map, its start pose is navigable), builds the vocabulary, pretrains the depth
encoder when none is given (depth auto-encoding on the training houses, saved in the run
folder), and trains. :func:`run_eval_continuous` rolls a checkpoint out greedily and writes
VLN-CE's submission (``{episode_id: [{position, heading, stop}, ...]}``), which ``vlnkit score
--world W`` scores.

Real R2R-CE on Matterport3D: a user with habitat-sim and the MP3D meshes passes a
``ContinuousBackend`` over ``habitat_sim.PathFinder`` (see :mod:`vlnkit.scenes.backend`) to
:class:`~vlnkit.envs.continuous.ContinuousEnv`, and an observation builder that renders through
habitat-sim's RGB-D sensors with the same ``rgb_features``/``depth_features`` keys in place of
:class:`~vlnkit.envs.egocentric.EgocentricObservation`; the policies and the trainer are unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from vlnkit.agents import registry
from vlnkit.agents.policy import NavPolicy
from vlnkit.agents.text import Vocabulary
from vlnkit.config import ConfigBase
from vlnkit.datasets import read_r2r_ce
from vlnkit.datasets.episode import Episode
from vlnkit.envs.continuous import ContinuousEnv, episode_floors
from vlnkit.envs.depth_encoder import load_depth_encoder, pretrain_depth_encoder, save_depth_encoder
from vlnkit.envs.egocentric import EgocentricConfig, EgocentricObservation
from vlnkit.errors import DataFormatError, UnknownScanError
from vlnkit.io import write_json
from vlnkit.paths import check_output_dir, check_output_file
from vlnkit.scenes.backend import Floor, OccupancyBackend
from vlnkit.scenes.procedural.coords import habitat_to_matterport
from vlnkit.scenes.procedural.occupancy import OccupancyMap
from vlnkit.scenes.procedural.worldmaps import WorldMaps
from vlnkit.training import checkpoint as ckpt
from vlnkit.training.continuous import ContinuousTrainConfig

Log = Callable[[str], None]
VOCAB_MIN_COUNT = 2  # words seen fewer times in the training instructions map to <UNK>


def read_ce_episodes(path: str | Path) -> list[Episode]:
    """R2R-CE episodes of ``path``, with its ``_gt`` oracle file when one lies beside it."""
    path = Path(path)
    gt = path.with_name(path.name.removesuffix(".json.gz") + "_gt.json.gz")
    eps = read_r2r_ce(path, gt_path=gt if gt.is_file() else None)
    if not eps:
        raise DataFormatError("holds no episodes", path=path)
    return eps


def episode_maps(
    episodes: Sequence[Episode], world: Mapping[Floor, OccupancyMap], source: str | Path
) -> dict[Floor, OccupancyMap]:
    """The occupancy map of every episode's floor; a named error for a missing map or a start in a wall."""
    floors: dict[Floor, OccupancyMap] = {}
    for ep, key in zip(episodes, episode_floors(episodes), strict=True):
        if key not in floors:
            try:
                floors[key] = world[key]
            except (KeyError, UnknownScanError) as err:
                raise DataFormatError(
                    f"scan {key[0]!r} storey {key[1]} has no occupancy map ({err})",
                    path=source,
                    record=ep.instr_id,
                    field="scene_id",
                ) from None
    backend = OccupancyBackend(floors)
    for ep, key in zip(episodes, episode_floors(episodes), strict=True):
        assert ep.continuous is not None  # episode_floors checked it
        x, y, _ = habitat_to_matterport(ep.continuous.start_position)
        if not backend.navigable(key, np.array([[x, y]]))[0]:
            raise DataFormatError(
                f"the start pose ({x:.2f}, {y:.2f}) lies inside a wall or an object (not "
                "navigable for a 0.1 m agent)",
                path=source,
                record=ep.instr_id,
                field="start_position",
            )
    return floors


def egocentric_builder(
    world: WorldMaps,
    scans: Sequence[str],
    config: EgocentricConfig,
    train_scans: Sequence[str],
    out: Path | None,
    log: Log,
) -> tuple[EgocentricObservation, EgocentricConfig]:
    """The observation builder, pretraining (and saving in ``out``) a depth encoder when none is given."""
    kept = out / "depth_encoder.safetensors" if out is not None else None
    if not config.depth_weights and kept is not None and kept.is_file():  # a resumed run's own encoder
        config = dataclasses.replace(config, depth_weights=str(kept.resolve()))
    if config.depth_weights:
        depth = load_depth_encoder(config.depth_weights)
    else:
        if out is None:
            raise DataFormatError("no depth encoder: set egocentric.depth_weights", field="depth_weights")
        log(f"pretraining the depth encoder (depth auto-encoding) on {len(train_scans)} training houses ...")
        depth, err = pretrain_depth_encoder([world.house(s) for s in train_scans], size=config.size)
        path = out / "depth_encoder.safetensors"
        save_depth_encoder(depth, path, {"objective": "depth auto-encoding", "l1": err, "size": config.size})
        config = dataclasses.replace(config, depth_weights=str(path.resolve()))
    houses = {s: world.house(s) for s in scans}
    return EgocentricObservation(houses, depth, config), config


def make_continuous_env(
    world: WorldMaps,
    episodes: Sequence[Episode],
    builder: EgocentricObservation,
    batch_size: int,
    max_steps: int,
    source: str | Path,
) -> ContinuousEnv:
    """A ContinuousEnv over the episodes' floors with egocentric observations."""
    floors = episode_maps(episodes, world, source)
    return ContinuousEnv(
        floors, episodes, batch_size=min(batch_size, len(episodes)), max_steps=max_steps, builders=[builder]
    )


def run_train_continuous(
    agent: str,
    world: Path,
    episodes: Path,
    out: Path,
    *,
    config: ContinuousTrainConfig,
    model: ConfigBase | None = None,
    val_episodes: Path | None = None,
    log: Log = print,
) -> dict[str, float]:
    """Train continuous agent ``agent`` (cma, seq2seq_ce) on a world's R2R-CE episodes into ``out``."""
    from vlnkit.training.continuous_trainer import ContinuousTrainer

    check_output_dir(out, "--out")
    maps = WorldMaps(world)
    train = read_ce_episodes(episodes)
    val = read_ce_episodes(val_episodes) if val_episodes is not None else []
    env_maps = episode_maps(train, maps, episodes)  # every bad episode fails here, before any training
    if val:
        episode_maps(val, maps, val_episodes or "")
    model_config: Any = registry.config_class(agent)() if model is None else model
    if not model_config.text.vocabulary:
        words = Vocabulary.build([e.instruction for e in train], min_count=VOCAB_MIN_COUNT).words[4:]
        model_config = dataclasses.replace(
            model_config, text=dataclasses.replace(model_config.text, vocabulary=tuple(words))
        )
    out.mkdir(parents=True, exist_ok=True)
    train_scans = sorted({k[0] for k in env_maps})
    scans = sorted({e.scan for e in [*train, *val]})
    builder, ego = egocentric_builder(maps, scans, config.egocentric, train_scans, out, log)
    config = dataclasses.replace(config, egocentric=ego)
    env = make_continuous_env(maps, train, builder, config.batch_size, config.max_steps, episodes)
    val_env = (
        make_continuous_env(maps, val, builder, 8, config.max_steps, val_episodes or "") if val else None
    )
    ckpt.seed_everything(config.seed)  # the model's init follows the seed, not what ran before in the process
    policy = cast(NavPolicy, registry.make_policy(agent, model_config))
    info = {
        "data": {
            "world": str(Path(world).resolve()),
            "episodes": str(episodes),
            "val_episodes": str(val_episodes or ""),
        },
        "approximation": ego.approximation(),
    }
    trainer = ContinuousTrainer(
        config,
        policy,
        env,
        train,
        out,
        val_env=val_env,
        val_episodes=val,
        run_info=info,
    )
    try:
        stats = trainer.fit()
    finally:
        trainer.close()
        builder.save_cache()
    log(
        f"trained {agent} for {config.iterations} updates into {out} (checkpoint: {out / 'checkpoint'}; "
        f"views rendered: {builder.renders} of {builder.lookups} looked up)"
    )
    return stats


def run_eval_continuous(
    checkpoint: Path,
    episodes: Path,
    out: Path,
    *,
    world: Path | None = None,
    batch_size: int = 16,
    score: bool = False,
    log: Log = print,
) -> dict[str, float] | None:
    """Greedy rollout of a continuous checkpoint; writes VLN-CE's submission; the scores when ``score``."""
    from vlnkit.training.agents import load_policy, run_config_of
    from vlnkit.training.continuous_eval import greedy_continuous, score_rollouts

    check_output_file(out, "--out")
    run = run_config_of(checkpoint)
    train = ContinuousTrainConfig.from_dict(run.get("train", {}))
    world = Path(world or run.get("data", {}).get("world", ""))
    if not (world / "houses").is_dir():
        raise DataFormatError("not a built world folder (no houses/); pass --world", path=world)
    policy, _ = load_policy(checkpoint)
    maps, eps = WorldMaps(world), read_ce_episodes(episodes)
    builder, _ = egocentric_builder(maps, sorted({e.scan for e in eps}), train.egocentric, [], None, log)
    env = make_continuous_env(maps, eps, builder, batch_size, train.max_steps, episodes)
    submission, collisions = greedy_continuous(policy, env, eps, torch.device("cpu"), progress=True)
    builder.save_cache()
    write_json(out, submission)
    log(f"wrote {len(submission)} continuous trajectories of {checkpoint} to {out}")
    return score_rollouts(submission, collisions, eps, env) if score else None
