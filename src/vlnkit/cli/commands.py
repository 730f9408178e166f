"""What each CLI verb does, as plain functions over the library (importable and testable)."""

from __future__ import annotations

import csv
import io
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vlnkit.io import atomic_open, write_json
from vlnkit.paths import (
    MAX_BATCH,
    MAX_EPISODE_STEPS,
    MAX_HOUSES,
    MAX_PATHS,
    MAX_STEPS,
    check_distance,
    check_int,
    check_output_dir,
    check_output_file,
    check_seed,
    resolve_data_path,
)

if TYPE_CHECKING:
    from vlnkit.datasets.episode import Episode
    from vlnkit.scenes import Scenes
    from vlnkit.scenes.procedural.house import House


def _scenes(connectivity: Path | None) -> Scenes:
    from vlnkit.scenes import Scenes

    return Scenes(resolve_data_path(connectivity, "connectivity", "--connectivity"))


def _episodes(path: Path, kind: str = "r2r") -> list[Episode]:
    """The episodes of an --episodes file; a file that holds none is an error naming it."""
    from vlnkit.datasets import load_episodes
    from vlnkit.errors import DataFormatError

    resolved = resolve_data_path(path, kind, "--episodes")
    episodes = load_episodes(resolved)
    if not episodes:
        raise DataFormatError("holds no episodes", path=resolved)
    return episodes


def _checked_episodes(path: Path, scenes: Scenes) -> list[Episode]:
    """:func:`_episodes` whose reference paths are walks on known viewpoints of known scans."""
    from vlnkit.datasets.episode import check_reference_paths

    episodes = _episodes(path)
    check_reference_paths(episodes, scenes, resolve_data_path(path, "r2r", "--episodes"))
    return episodes


@contextmanager
def resumable(out: Path) -> Iterator[None]:
    """Turn Ctrl-C into one line saying that the same command resumes, and exit code 130."""
    try:
        yield
    except KeyboardInterrupt:
        print(f"vlnkit: interrupted; run the same command again to resume from what is saved in {out}",
              file=sys.stderr)
        raise SystemExit(130) from None


def score(
    submission: Path,
    episodes: Path,
    connectivity: Path | None,
    per_episode: Path | None,
    all_instructions: bool,
    success_distance: float,
    *,
    world: Path | None = None,
) -> None:
    """Score a submission file (discrete or continuous, told apart by its shape); print JSON."""
    from vlnkit.datasets.submission import parse_submission
    from vlnkit.evaluation import ScoreConfig, score_rows, score_submission
    from vlnkit.evaluation.continuous_scorer import is_continuous_submission
    from vlnkit.io import read_json

    check_distance(success_distance, "--success-distance")
    if per_episode is not None:
        check_output_file(per_episode, "--per-episode")
    data = read_json(submission)
    if is_continuous_submission(data):
        summary = _score_continuous(data, submission, episodes, world, per_episode, success_distance)
        print(json.dumps(summary, indent=2))
        return
    config = ScoreConfig(
        success_distance=success_distance, max_instructions_per_path=None if all_instructions else 3
    )
    results = parse_submission(data, submission)
    scores, summary = score_submission(
        results, _episodes(episodes), _scenes(connectivity), config, source=str(submission)
    )
    if per_episode is not None:
        write_rows(per_episode, score_rows(scores))
    print(json.dumps(summary, indent=2))


def _score_continuous(data: Any, submission: Path, episodes: Path, world: Path | None,
                      per_episode: Path | None, success_distance: float) -> dict[str, float]:
    """Score a VLN-CE submission on a world's occupancy maps (its episodes' _gt file when beside them)."""
    from vlnkit.datasets import read_r2r_ce
    from vlnkit.errors import ConfigError, DataFormatError
    from vlnkit.evaluation.continuous_scorer import (
        continuous_rows,
        parse_continuous_submission,
        score_continuous_submission,
    )
    from vlnkit.scenes.procedural.worldmaps import WorldMaps

    if world is None:
        raise ConfigError(f"{submission}: a continuous (VLN-CE) submission needs --world "
                          "(a built world folder)")
    path = resolve_data_path(episodes, "r2r_ce", "--episodes")
    gt = path.with_name(path.name.removesuffix(".json.gz") + "_gt.json.gz")
    eps = read_r2r_ce(path, gt_path=gt if gt.is_file() else None)
    if not eps:
        raise DataFormatError("holds no episodes", path=path)
    results = parse_continuous_submission(data, submission)
    scores, summary = score_continuous_submission(results, eps, WorldMaps(world), success_distance,
                                                  source=str(submission))
    if per_episode is not None:
        write_rows(per_episode, continuous_rows(scores))
    return summary


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write per-episode rows atomically as CSV (``.csv``) or a JSON list (anything else)."""
    if path.suffix != ".csv":
        write_json(path, rows, indent=1)
        return
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else [])
    writer.writeheader()
    writer.writerows(rows)
    with atomic_open(path) as handle:
        handle.write(buffer.getvalue())


def baseline(agent: str, episodes: Path, out: Path, connectivity: Path | None, seed: int, *,
             world: Path | None = None) -> None:
    """Run a baseline agent over episodes and write the submission (continuous with ``world``)."""
    from vlnkit.agents.baselines import run_baseline
    from vlnkit.datasets.submission import write_submission

    check_seed(seed)
    check_output_file(out, "--out")
    if world is not None:
        _continuous_baseline(agent, episodes, out, world, seed)
        return
    scenes = _scenes(connectivity)
    eps = _checked_episodes(episodes, scenes)
    records = run_baseline(agent, eps, scenes, seed=seed)
    write_submission(out, records)
    print(f"wrote {len(records)} trajectories of the {agent} agent to {out}")


def _continuous_baseline(agent: str, episodes: Path, out: Path, world: Path, seed: int) -> None:
    """Run a continuous baseline on a world's occupancy maps; write VLN-CE's submission."""
    from vlnkit.agents.baselines import run_continuous_baseline
    from vlnkit.envs.continuous import episode_floors
    from vlnkit.evaluation.metrics import SUCCESS_DISTANCE
    from vlnkit.scenes.procedural.worldmaps import WorldMaps

    eps = _episodes(episodes, "r2r_ce")
    maps = WorldMaps(world)
    floors = {key: maps[key] for key in episode_floors(eps)}  # the floors the episodes start on
    submission, final = run_continuous_baseline(agent, eps, floors, seed=seed)
    write_json(out, submission)
    near = float((final < SUCCESS_DISTANCE).mean()) if len(final) else 0.0
    print(f"wrote {len(submission)} continuous trajectories of the {agent} agent to {out} "
          f"({near:.0%} end within {SUCCESS_DISTANCE:g} m of the goal)")


def bench_env(
    connectivity: Path | None, batch: int, steps: int, episode_length: int, seed: int, json_out: bool,
    action_space: str = "panoramic",
) -> None:
    """Time the batched env on the random-walk workload and print the figures."""
    import sys

    from vlnkit.bench import VAL_UNSEEN_SCANS, bench_random_walk

    check_int(batch, "--batch", 1, MAX_BATCH)
    check_int(steps, "--steps", 1, MAX_STEPS)
    check_int(episode_length, "--episode-length", 1, MAX_EPISODE_STEPS)
    check_seed(seed)
    result = bench_random_walk(
        _scenes(connectivity), VAL_UNSEEN_SCANS, batch=batch, steps=steps,
        episode_length=episode_length, seed=seed, action_space=action_space,
    )
    table = sys.stderr if json_out else sys.stdout  # with --json, stdout holds the JSON alone
    for key, value in result.items():
        print(f"{key:>28}: {value}", file=table)
    if json_out:
        print(json.dumps(result))


def regions(house_files: list[Path], out: Path) -> None:
    """Write a region file per Matterport .house file into ``out``."""
    from vlnkit.scenes.regions import matterport_regions, write_regions

    check_output_dir(out, "--out")
    for path in house_files:
        labels = matterport_regions(path)
        write_regions(out, path.stem, labels)
        print(f"{path.stem}: {len(labels)} viewpoints labelled -> {out / (path.stem + '.json')}")


def world_build(
    out: Path, houses: int, seed: int, paths_per_house: int, features: bool, goals_per_start: int = 1
) -> None:
    """Build a procedural world and print where its parts are."""
    from vlnkit.worlds.build import build_world
    from vlnkit.worlds.config import WorldConfig

    check_int(houses, "--houses", 1, MAX_HOUSES)
    check_int(paths_per_house, "--paths-per-house", 1, MAX_PATHS)
    check_seed(seed)
    check_output_dir(out, "--out")
    config = WorldConfig(houses=houses, seed=seed, paths_per_house=paths_per_house, features=features,
                         goals_per_start=goals_per_start)
    with resumable(out):
        manifest = build_world(config, out)
    print(json.dumps(manifest["counts"], indent=1))


def _house(world: Path, scan: str) -> House:
    from vlnkit.errors import UnknownScanError
    from vlnkit.scenes.procedural.serialize import read_house

    path = world / "houses" / f"{scan}.json"
    if not path.exists():
        raise UnknownScanError(f"{world}: no house {scan!r} (expected {path})")
    return read_house(path)


def world_render(world: Path, scan: str, viewpoint: str, out: Path) -> None:
    """Write a viewpoint's panorama strip (RGB, depth, semantics)."""
    from vlnkit.worlds.pictures import panorama_strip, save_png

    check_output_file(out, "--out")
    save_png(out, panorama_strip(_house(world, scan), viewpoint))
    print(f"wrote {out}")


def world_map(world: Path, scan: str, out: Path, trajectory: Path | None, instr_id: str | None,
              storey: int) -> None:
    """Write a floor plan, with a submission's trajectory over its reference path when asked."""
    from vlnkit.errors import ConfigError
    from vlnkit.worlds.pictures import plan_picture, save_png

    if (trajectory is None) != (instr_id is None):
        given, missing = ("--trajectory", "--instr-id") if instr_id is None else ("--instr-id",
                                                                                  "--trajectory")
        raise ConfigError(f"{given} needs {missing}: a submission file and which of its episodes to draw")
    check_output_file(out, "--out")
    house = _house(world, scan)
    if not 0 <= storey < house.storeys:
        raise ConfigError(f"--storey {storey}: house {scan!r} has storeys 0 to {house.storeys - 1}")
    reference: list[str] = []
    walked: list[str] = []
    if trajectory is not None and instr_id is not None:
        walked = _walked(trajectory, instr_id, house)
        reference = _reference_path(world, instr_id)
    save_png(out, plan_picture(house, storey=storey, reference=reference, trajectory=walked))
    print(f"wrote {out}")


def _walked(trajectory: Path, instr_id: str, house: House) -> list[str]:
    """The viewpoints of episode ``instr_id`` of a submission, each one a viewpoint of ``house``."""
    from vlnkit.datasets.submission import read_submission
    from vlnkit.errors import SubmissionError, UnknownViewpointError

    sub = read_submission(trajectory)
    if instr_id not in sub:
        raise SubmissionError(f"instr_id {instr_id!r} is not in the submission", path=trajectory)
    known = {v.viewpoint_id for v in house.viewpoints}
    walked = [e[0] for e in sub[instr_id]]
    for k, viewpoint in enumerate(walked):
        if viewpoint not in known:
            raise UnknownViewpointError(f"viewpoint {viewpoint!r:.60} (step {k}) is not in house "
                                        f"{house.scan!r}", path=trajectory, record=instr_id,
                                        field="trajectory")
    return walked


def _reference_path(world: Path, instr_id: str) -> list[str]:
    """The reference path of an R2R episode of the world, looked up in every split."""
    from vlnkit.datasets import load_episodes

    for split in ("val_unseen", "val_seen", "train"):
        path = world / "r2r" / f"R2R_{split}.json"
        if path.exists():
            for ep in load_episodes(path):
                if ep.instr_id == instr_id:
                    return list(ep.path)
    return []
