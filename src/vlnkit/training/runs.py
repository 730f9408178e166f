"""Training and evaluation runs as library calls, the ones ``vlnkit train``/``eval``/``speaker`` make.

Each call takes typed configs and paths, loads the data, and writes its run folder or file:

- :func:`run_train` trains a registered agent into a run folder (resuming a run found there);
- :func:`run_eval` rolls a checkpoint out greedily and writes an official-format submission;
- :func:`run_speaker_train` and :func:`run_speaker_augment` train EnvDrop's speaker and write
  the R2R file of new paths it describes.

Paths of data may be relative to ``$VLNKIT_DATA`` (and the connectivity folder defaults to it),
as on the command line. The CLI verbs are thin wrappers over these; experiment scripts call
them directly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vlnkit.config import ConfigBase
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.paths import (
    MAX_BATCH,
    MAX_PATHS,
    check_device,
    check_int,
    check_output_dir,
    check_output_file,
    check_seed,
    resolve_data_path,
)
from vlnkit.training.agents import DataSources
from vlnkit.training.config import TrainConfig

if TYPE_CHECKING:
    from vlnkit.agents.speaker import SpeakerConfig
    from vlnkit.datasets.episode import Episode
    from vlnkit.scenes import Scenes
    from vlnkit.training.speaker import SpeakerTrainConfig

Log = Callable[[str], None]


def scenes_at(connectivity: Path | None) -> Scenes:
    """The scenes of a connectivity folder (default: ``$VLNKIT_DATA/mp3d/connectivity``)."""
    from vlnkit.scenes import Scenes

    return Scenes(resolve_data_path(connectivity, "connectivity", "--connectivity"))


def episodes_at(path: Path, scenes: Scenes | None = None) -> list[Episode]:
    """The episodes of one file (a relative path is also looked up under ``$VLNKIT_DATA``).

    A file that holds no episodes is an error naming it; with ``scenes``, so is a reference path
    on an unknown scan or viewpoint, or one that jumps between viewpoints that are not neighbours.
    """
    from vlnkit.datasets import load_episodes
    from vlnkit.datasets.episode import check_reference_paths

    resolved = resolve_data_path(path, "r2r", "--episodes")
    episodes = load_episodes(resolved)
    if not episodes:
        raise DataFormatError("holds no episodes", path=resolved)
    if scenes is not None:
        check_reference_paths(episodes, scenes, resolved)
    return episodes


def training_episodes(files: Sequence[Path], scenes: Scenes | None = None) -> list[Episode]:
    """The episodes of every file, concatenated; an instr_id in two files is an error naming both."""
    if not files:
        raise ConfigError("--episodes: expected at least one training episode file, got none")
    out: list[Episode] = []
    first: dict[str, int] = {}  # instr_id -> index of the file it came from
    for k, file in enumerate(files):
        found = episodes_at(file, scenes)
        for episode in found:
            j = first.setdefault(episode.instr_id, k)
            if j != k:
                raise DataFormatError(f"duplicate instr_id: {files[j]} has it too (ids must be unique "
                                      "across --episodes files)", path=file, record=episode.instr_id,
                                      field="instr_id")
        out.extend(found)
    return out


def run_train(
    agent: str, episodes: Path | Sequence[Path], out: Path, *, config: TrainConfig,
    model: ConfigBase | None = None, connectivity: Path | None = None, val_episodes: Path | None = None,
    sources: DataSources | None = None, log: Log = print,
) -> dict[str, float]:
    """Train registered agent ``agent`` on one or several episode files into ``out`` (resuming a run there).

    ``model`` is the agent's config (None: its defaults); its vocabulary is built from the
    training episodes and its feature switches follow ``sources``. Returns the final statistics.
    """
    from vlnkit.agents import registry
    from vlnkit.training.agents import build_policy, builders_for, fit_config, inherit_vocabulary
    from vlnkit.training.distributed import fit_on_ranks
    from vlnkit.training.trainer import Trainer

    sources = sources or DataSources()
    model_config = registry.config_class(agent)() if model is None else model
    if config.rl_weight > 0 and not getattr(model_config, "value_head", True):
        raise ConfigError(f"--rl-weight {config.rl_weight} needs a critic: add --value-head "
                          f"({agent} has no value head by default)")
    files = [episodes] if isinstance(episodes, (str, Path)) else list(episodes)
    check_output_dir(out, "--out")
    scenes = scenes_at(connectivity)
    train = training_episodes(files, scenes)
    val = episodes_at(val_episodes, scenes) if val_episodes is not None else []
    if config.init_from:  # a scratch encoder's embeddings fit only the vocabulary they were trained on
        model_config = inherit_vocabulary(model_config, config.init_from)
    model_config = fit_config(model_config, train, sources)
    return fit_on_ranks(
        config.device,
        config.seed,
        lambda info: Trainer(config, build_policy(agent, model_config), scenes, train, out, val_episodes=val,
                             builders=builders_for(sources), model_config=model_config.to_dict(), dist=info,
                             run_info={"data": {"episodes": [str(f) for f in files], **sources.to_dict()}}),
        log,
        f"trained {agent} for {config.iterations} iterations into {out} (checkpoint: {out / 'checkpoint'})",
    )


def run_eval(
    checkpoint: Path, episodes: Path, out: Path, *, connectivity: Path | None = None,
    sources: DataSources | None = None, batch_size: int = 64, device: str = "auto", score: bool = False,
    world: Path | None = None, record_steps: bool = False, log: Log = print,
) -> dict[str, float] | None:
    """Roll a checkpoint's policy out greedily over ``episodes``, write the submission; scores if ``score``.

    Observation sources not given in ``sources`` are the run's (its config.json), and torch
    runs on the run's ``cpu_threads``. ``world`` (a built procedural world) replaces a continuous
    run's recorded world, and gives a graph run its ``connectivity`` when that is not given.
    ``record_steps`` adds the policy's per-step action probabilities to every record (graph runs).
    """
    import torch

    from vlnkit.datasets.submission import write_submission
    from vlnkit.evaluation import score_submission
    from vlnkit.training.agents import builders_for, load_policy, run_config_of, run_sources
    from vlnkit.training.distributed import pick_device
    from vlnkit.training.evaluate import greedy_trajectories, submission_of
    from vlnkit.training.rollouts import make_env, module_of

    check_int(batch_size, "--batch-size", 1, MAX_BATCH)
    check_device(device)
    check_output_file(out, "--out")
    run = run_config_of(checkpoint)
    if run.get("kind") == "continuous":  # a VLN-CE run (vlnkit train cma): its world is in config.json
        from vlnkit.training.continuous_runs import run_eval_continuous

        if record_steps:
            raise ConfigError("--record-steps: continuous (VLN-CE) runs have no step records yet")
        return run_eval_continuous(checkpoint, episodes, out, world=world, batch_size=batch_size, score=score,
                                   log=log)
    if connectivity is None and world is not None:
        connectivity = world / "connectivity"
    sources = run_sources(checkpoint, sources or DataSources())
    threads = run.get("train", {}).get("cpu_threads")
    if isinstance(threads, int) and threads > 0:
        torch.set_num_threads(threads)
    policy, _ = load_policy(checkpoint)
    torch_device = pick_device(device)
    module_of(policy).to(torch_device)
    scenes = scenes_at(connectivity)
    eps = episodes_at(episodes, scenes)
    env = make_env(policy, scenes, sorted({e.scan for e in eps}), min(batch_size, len(eps)),
                   max_steps=int(run.get("train", {}).get("max_steps", 0)), builders=builders_for(sources))
    records = greedy_trajectories(policy, env, eps, torch_device, progress=True, record_steps=record_steps)
    write_submission(out, records)
    log(f"wrote {len(records)} trajectories of {checkpoint} to {out}")
    if not score:
        return None
    return score_submission(submission_of(records), eps, scenes, source=str(out))[1]


def run_speaker_train(
    episodes: Path, out: Path, *, config: SpeakerTrainConfig, model: SpeakerConfig | None = None,
    connectivity: Path | None = None, val_episodes: Path | None = None,
    sources: DataSources | None = None, log: Log = print,
) -> dict[str, float]:
    """Train the speaker on the paths and instructions of ``episodes`` into ``out`` (resuming a run there)."""
    from vlnkit.agents.speaker import SpeakerConfig
    from vlnkit.training.speaker import train_speaker

    check_output_dir(out, "--out")
    scenes = scenes_at(connectivity)
    train = episodes_at(episodes, scenes)
    val = episodes_at(val_episodes, scenes) if val_episodes is not None else []
    data: dict[str, Any] = {"episodes": str(episodes),
                            "val_episodes": None if val_episodes is None else str(val_episodes)}
    stats = train_speaker(config, SpeakerConfig() if model is None else model, scenes,
                          train, out, val_episodes=val, sources=sources or DataSources(), data=data)
    log(f"trained the speaker for {config.iterations} iterations into {out} "
        f"(checkpoint: {out / 'checkpoint'})")
    return stats


def run_speaker_augment(
    checkpoint: Path, scans_from: Path, paths: int, out: Path, *, connectivity: Path | None = None,
    sources: DataSources | None = None, seed: int = 0, greedy: bool = True, batch_size: int = 64,
    log: Log = print,
) -> int:
    """Sample paths on the scans of ``scans_from``, describe them, write ``out``; the count written."""
    from vlnkit.datasets.r2r import write_r2r
    from vlnkit.training.agents import builders_for, run_sources
    from vlnkit.training.speaker import AUG_FIRST_PATH_ID, augment, load_speaker

    check_int(paths, "--paths", 1, MAX_PATHS)
    check_int(batch_size, "--batch-size", 1, MAX_BATCH)
    check_seed(seed)
    check_output_file(out, "--out")
    speaker, _ = load_speaker(checkpoint)
    real = episodes_at(scans_from)
    scans = sorted({e.scan for e in real})
    # Above every path id of the real file too, so the two files can be trained on together.
    first = max([AUG_FIRST_PATH_ID, *(e.path_id + 1 for e in real if e.path_id is not None)])
    builders = builders_for(run_sources(checkpoint, sources or DataSources()))
    episodes = augment(speaker, scenes_at(connectivity), scans, paths, seed=seed, builders=builders,
                       greedy=greedy, first_path_id=first, batch_size=batch_size)
    write_r2r(out, episodes)
    log(f"wrote {len(episodes)} augmented episodes ({paths} asked) on {len(scans)} scans to {out}")
    return len(episodes)
