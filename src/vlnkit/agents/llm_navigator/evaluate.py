"""One evaluation of the LLM navigator on a world folder, written to disk (what ``vlnkit llm eval`` runs).

``world`` is a built procedural world (``vlnkit world build``) or a data folder laid out like
``$VLNKIT_DATA``. The task is ``continuous`` (VLN-CE episodes ``r2r_ce/{split}/{split}.json.gz``
on the houses' occupancy maps; the default where that file exists) or ``discrete`` (R2R
episodes ``r2r/R2R_{split}.json`` on the nav-graphs of ``connectivity/`` or
``mp3d/connectivity/``, described by the REVERIE objects of ``reverie/BBox/`` when present).
Written into ``out``: ``submission.json`` (the task's official format), ``episodes`` -
the evaluated episodes as their own file (``R2R_{split}.json`` or ``{split}.json.gz`` with
its ``_gt``), so that ``vlnkit score`` scores exactly them - ``ledger.jsonl`` (one line per
LLM decision), ``llm_cache.jsonl`` (every answer, for replay), ``episodes.json`` (per-episode
summaries and failures) and ``summary.json`` (scores, loops, tokens, latency, answer paths).
"""

from __future__ import annotations

import gzip
import json
import shutil
import time
from pathlib import Path
from typing import Any

from vlnkit.agents.llm_navigator.configuration_llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.run import NavigatorRun, run_continuous, run_discrete
from vlnkit.datasets import load_episodes, read_r2r_ce
from vlnkit.datasets.episode import Episode
from vlnkit.datasets.r2r import write_r2r
from vlnkit.datasets.submission import parse_submission
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.evaluation import ScoreConfig, score_submission
from vlnkit.evaluation.continuous_scorer import parse_continuous_submission, score_continuous_submission
from vlnkit.io import write_json
from vlnkit.llm.cache import CACHE_FILE, ResponseCache
from vlnkit.llm.client import ChatClient
from vlnkit.llm.config import LLMConfig
from vlnkit.llm.ledger import LEDGER_FILE, Ledger, summarize
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.scenes.procedural.worldmaps import WorldMaps

TASKS = ("continuous", "discrete")


def default_task(world: Path, split: str) -> str:
    """continuous where the world has VLN-CE episodes for the split, else discrete."""
    return "continuous" if (world / "r2r_ce" / split / f"{split}.json.gz").is_file() else "discrete"


def _connectivity(world: Path) -> Path:
    for sub in ("connectivity", "mp3d/connectivity"):
        if (world / sub).is_dir():
            return world / sub
    raise DataFormatError("no nav-graphs: expected connectivity/ or mp3d/connectivity/", path=world)


def _filter_gz(src: Path, dst: Path, ids: set[str], keyed: bool) -> None:
    """Copy a VLN-CE ``.json.gz`` keeping only episodes ``ids`` (``keyed``: the _gt file's mapping)."""
    data = json.loads(gzip.decompress(src.read_bytes()))
    if keyed:
        data = {k: v for k, v in data.items() if k in ids}
    else:
        data["episodes"] = [e for e in data["episodes"] if str(e["episode_id"]) in ids]
    write_json(dst, data)


def _continuous_episodes(world: Path, split: str, limit: int | None, out: Path) -> tuple[list[Episode], Path]:
    path = world / "r2r_ce" / split / f"{split}.json.gz"
    gt = path.with_name(f"{split}_gt.json.gz")
    eps = read_r2r_ce(path, gt_path=gt if gt.is_file() else None)[:limit]
    if not eps:
        raise DataFormatError("holds no episodes", path=path)
    ids = {e.instr_id for e in eps}
    mine = out / f"{split}.json.gz"
    _filter_gz(path, mine, ids, keyed=False)
    if gt.is_file():
        _filter_gz(gt, out / f"{split}_gt.json.gz", ids, keyed=True)
    return eps, mine


def _discrete_episodes(world: Path, split: str, limit: int | None, out: Path) -> tuple[list[Episode], Path]:
    path = world / "r2r" / f"R2R_{split}.json"
    if not path.is_file():
        raise DataFormatError(f"no R2R episodes for split {split!r}", path=path)
    eps = load_episodes(path)[:limit]
    if not eps:
        raise DataFormatError("holds no episodes", path=path)
    mine = out / f"R2R_{split}.json"
    write_r2r(mine, eps)
    return eps, mine


def _client(llm: LLMConfig, out: Path, replay: bool, cache_from: Path | None) -> ChatClient:
    """A client caching into ``out`` (seeded from ``cache_from``); in replay, ``cache_from``'s read-only."""
    if replay:
        if cache_from is None:
            raise ConfigError("--replay needs --cache-from DIR (a finished evaluation's folder)")
        return ChatClient(llm, ResponseCache(Path(cache_from), read_only=True), replay=True)
    mine = out / CACHE_FILE
    if cache_from is not None and (Path(cache_from) / CACHE_FILE).resolve() != mine.resolve():
        shutil.copyfile(ResponseCache(Path(cache_from), read_only=True).path, mine)
    return ChatClient(llm, ResponseCache(mine))


def score_run(task: str, run: NavigatorRun, episodes: list[Episode], world: Path) -> dict[str, float]:
    """The official scores of a run's submission on its episodes."""
    if task == "continuous":
        sub = parse_continuous_submission(run.submission, "submission")
        return score_continuous_submission(sub, episodes, WorldMaps(world))[1]
    sub_d = parse_submission(run.submission, "submission")
    return score_submission(
        sub_d,
        episodes,
        Scenes(_connectivity(world), cache=False),
        ScoreConfig(max_instructions_per_path=None),
    )[1]


def evaluate(
    world: Path,
    out: Path,
    llm: LLMConfig,
    nav: LLMNavigatorConfig,
    *,
    split: str = "val_unseen",
    limit: int | None = None,
    task: str | None = None,
    replay: bool = False,
    cache_from: Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run, write every output file into ``out``, and return the summary."""
    world, out = Path(world), Path(out)
    task = task or default_task(world, split)
    if task not in TASKS:
        raise ConfigError(f"task: expected one of {', '.join(TASKS)}, got {task!r}")
    out.mkdir(parents=True, exist_ok=True)
    client = _client(llm, out, replay, cache_from)
    ledger = Ledger(out / LEDGER_FILE)
    start = time.perf_counter()
    if task == "continuous":
        eps, ep_file = _continuous_episodes(world, split, limit, out)
        maps = WorldMaps(world)
        run = run_continuous(eps, maps.__getitem__, maps.house, client, nav, ledger, progress)
    else:
        eps, ep_file = _discrete_episodes(world, split, limit, out)
        bbox = world / "reverie" / "BBox"
        run = run_discrete(
            eps,
            Scenes(_connectivity(world)),
            ObjectAnnotations(bbox) if bbox.is_dir() else None,
            client,
            nav,
            ledger,
            progress,
        )
    wall = time.perf_counter() - start
    write_json(out / "submission.json", run.submission)
    write_json(out / "episodes.json", run.episodes, indent=1)
    summary = {
        "task": task,
        "split": split,
        "episodes": len(eps),
        "episode_file": str(ep_file),
        "scores": score_run(task, run, eps, world),
        **summarize(ledger.records),
        "loops": sum(e["loops"] for e in run.episodes),
        "recoveries": sum(e["recoveries"] for e in run.episodes),
        "server_calls": client.server_calls,
        "wall_s": round(wall, 1),
        "llm": llm.to_dict(),
        "navigator": nav.to_dict(),
    }
    write_json(out / "summary.json", summary, indent=1)
    return summary
