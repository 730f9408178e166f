"""What a view shows: episodes, and per submission its trajectories, step records and scores.

A submission is the official R2R results file ``[{instr_id, trajectory: [[vp, heading,
elevation], ...]}]``. A record may also carry ``steps``: one entry per trajectory entry, each
``null`` or an object whose optional ``scores`` (label -> number, e.g. the policy's probability
of each candidate viewpoint, or attention weights) and ``notes`` (text, e.g. an LLM navigator's
reasoning or a detected backtrack) the episode page shows at that step; any other keys of an
entry are shown as they are. Files without ``steps`` are plain submissions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vlnkit.datasets.episode import Episode
from vlnkit.datasets.submission import Submission, parse_submission
from vlnkit.errors import DataFormatError, SubmissionError, UnknownScanError
from vlnkit.evaluation.continuous_scorer import is_continuous_submission
from vlnkit.evaluation.scorer import EpisodeScore, ScoreConfig, score_submission, scored_episodes
from vlnkit.io import read_json
from vlnkit.scenes import Scenes
from vlnkit.scenes.connectivity import connectivity_path
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.validation import describe, finite_float
from vlnkit.viewer.config import ViewConfig

StepRecord = dict[str, Any]  # {"scores": {label: float}, "notes": str, ...other keys as read}
MAX_STEP_SCORES = 1000  # labels of one step's scores: far past any action space


@dataclass(frozen=True)
class Run:
    """One submission: its trajectories, optional step records, and every episode's scores."""

    name: str  # the file's stem (made unique among the runs shown)
    path: Path
    trajectories: Submission
    steps: dict[str, tuple[StepRecord | None, ...]]  # instr_id -> one record per trajectory entry
    scores: dict[str, EpisodeScore]
    summary: dict[str, float]  # what `vlnkit score` prints for the same files


@dataclass(frozen=True)
class ViewData:
    """Everything a view shows, loaded and scored before the first page is served."""

    episodes: list[Episode]  # the scored episodes, in file order
    episodes_path: Path
    runs: list[Run]
    scenes: Scenes
    world: Path | None  # a built procedural world (floor plans, panoramas), else None
    objects: ObjectAnnotations | None  # object boxes per viewpoint (REVERIE BBox), when found
    config: ViewConfig


def _step_record(item: Any, path: Path, index: int, k: int) -> StepRecord | None:
    """One ``steps`` entry: null, or an object with optional numeric ``scores`` and text ``notes``."""
    field = f"steps[{k}]"
    if item is None:
        return None
    if not isinstance(item, dict):
        raise DataFormatError(f"expected null or an object, got {describe(item)}", path=path, record=index,
                              field=field)
    out = dict(item)
    scores = item.get("scores")
    if scores is not None:
        if not isinstance(scores, dict) or len(scores) > MAX_STEP_SCORES:
            raise DataFormatError(f"expected an object of at most {MAX_STEP_SCORES} label: number pairs, "
                                  f"got {describe(scores)}", path=path, record=index, field=f"{field}.scores")
        out["scores"] = {str(label): finite_float(value, path=path, record=index,
                                                  field=f"{field}.scores[{str(label)[:40]}]")
                         for label, value in scores.items()}
    if "notes" in item and not isinstance(item["notes"], str):
        raise DataFormatError(f"expected text, got {describe(item['notes'])}", path=path, record=index,
                              field=f"{field}.notes")
    return out


def parse_steps(data: Any, path: Path) -> dict[str, tuple[StepRecord | None, ...]]:
    """The optional per-step records of a (valid) submission's records, by instr_id."""
    out: dict[str, tuple[StepRecord | None, ...]] = {}
    for index, record in enumerate(data):
        steps = record.get("steps")
        if steps is None:
            continue
        length = len(record["trajectory"])
        if not isinstance(steps, list) or len(steps) != length:
            raise DataFormatError(f"expected a list of {length} step records (one per trajectory entry), "
                                  f"got {describe(steps)}", path=path, record=index, field="steps")
        out[str(record["instr_id"])] = tuple(_step_record(s, path, index, k) for k, s in enumerate(steps))
    return out


def _unique_names(paths: Sequence[Path]) -> list[str]:
    """File stems, with ``-2``, ``-3`` ... after a repeated one."""
    names: list[str] = []
    for path in paths:
        name, k = path.stem, 2
        while name in names:
            name, k = f"{path.stem}-{k}", k + 1
        names.append(name)
    return names


def check_scans(episodes: Sequence[Episode], scenes: Scenes, world: Path | None, source: Path) -> None:
    """Every episode's scan has a nav-graph (and, in a world, a house): else a named error."""
    for episode in episodes:
        missing = None
        if episode.scan not in scenes:
            missing = connectivity_path(scenes.directory, episode.scan)
        elif world is not None and not (world / "houses" / f"{episode.scan}.json").is_file():
            missing = world / "houses" / f"{episode.scan}.json"
        if missing is not None:
            raise UnknownScanError(f"scan {episode.scan!r} is not available (no {missing})", path=source,
                                   record=episode.instr_id, field="scan")


def load_run(path: Path, name: str, episodes: Sequence[Episode], scenes: Scenes, config: ViewConfig,
             episodes_path: Path) -> Run:
    """Read, validate and score one submission file against the episodes."""
    data = read_json(path)
    if is_continuous_submission(data):
        raise SubmissionError("a continuous (VLN-CE) submission: vlnkit view shows discrete ones "
                              "([{instr_id, trajectory}]); score it with vlnkit score --world", path=path)
    trajectories = parse_submission(data, path)
    score_config = ScoreConfig(success_distance=config.success_distance,
                               max_instructions_per_path=None if config.all_instructions else 3)
    try:
        scores, summary = score_submission(trajectories, episodes, scenes, score_config, source=str(path))
    except SubmissionError as err:
        raise SubmissionError(f"{err} (episodes read from {episodes_path}: is the submission for another "
                              "split or dataset?)") from None
    return Run(name=name, path=path, trajectories=trajectories, steps=parse_steps(data, path),
               scores={s.instr_id: s for s in scores}, summary=summary)


def load_view_data(
    submissions: Sequence[Path],
    episodes: Sequence[Episode],
    episodes_path: Path,
    scenes: Scenes,
    *,
    world: Path | None = None,
    objects: ObjectAnnotations | None = None,
    config: ViewConfig | None = None,
) -> ViewData:
    """Score every submission on the episodes (as `vlnkit score` does) and gather what pages show."""
    config = config or ViewConfig()
    if not submissions:
        raise SubmissionError("no submission file to view")
    score_config = ScoreConfig(max_instructions_per_path=None if config.all_instructions else 3)
    shown = scored_episodes(episodes, score_config)
    if not shown:
        raise DataFormatError("holds no episodes to show", path=episodes_path)
    check_scans(shown, scenes, world, episodes_path)
    names = _unique_names(submissions)
    runs = [load_run(p, n, episodes, scenes, config, episodes_path) for p, n in zip(submissions, names,
                                                                                     strict=True)]
    return ViewData(episodes=shown, episodes_path=episodes_path, runs=runs, scenes=scenes, world=world,
                    objects=objects, config=config)
