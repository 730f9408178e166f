"""Evaluate the LLM navigator over episodes: continuous procedural houses or nav-graphs; submission out.

:func:`run_navigator` rolls a batch of ``LLMConfig.concurrency`` episodes at a time (padding the
last batch with agents that stop at once) and returns the submission in the world's official
format - VLN-CE's ``{episode_id: [{position, heading, stop}, ...]}`` or R2R's
``[{instr_id, trajectory}]`` - with one summary per episode (decisions, loops, recoveries,
answer paths, failures). Progress shows on stderr with tqdm.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from vlnkit.agents.llm_navigator.configuration_llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.modeling_llm_navigator import EpisodeState, LLMNavigator
from vlnkit.agents.llm_navigator.world_views import GraphWorld, HouseWorld
from vlnkit.datasets.episode import Episode
from vlnkit.envs.continuous import ContinuousEnv, episode_floors, vlnce_entries
from vlnkit.envs.panoramic import PanoramicEnv
from vlnkit.llm.client import ChatClient
from vlnkit.llm.ledger import Ledger
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.occupancy import OccupancyMap

LOW_LEVEL_STEPS = 500  # VLN-CE's action limit; the decision budget ends episodes long before


@dataclass
class NavigatorRun:
    """What one evaluation returns: the submission and the per-episode summaries, in episode order."""

    submission: Any  # VLN-CE dict (continuous) or R2R list (discrete)
    episodes: list[dict[str, Any]]


def _batches(episodes: Sequence[Episode], b: int) -> list[tuple[list[Episode], list[bool]]]:
    """Episodes in batches of ``b``, the last padded with its first episode (flagged not live)."""
    out = []
    for lo in range(0, len(episodes), b):
        chunk = list(episodes[lo : lo + b])
        out.append((chunk + [chunk[0]] * (b - len(chunk)), [True] * len(chunk) + [False] * (b - len(chunk))))
    return out


def _drive(env: ContinuousEnv | PanoramicEnv, nav: LLMNavigator, episodes: Sequence[Episode], b: int,
           progress: bool) -> Iterator[tuple[dict[str, Any], EpisodeState]]:
    """Run ``nav`` over every episode in batches of ``b``; yield each live episode's (record, state).

    The navigator is closed when the episodes end or the caller stops early.
    """
    try:
        for batch, live in tqdm(
            _batches(episodes, b), disable=not progress, desc="llm episodes", unit="batch"
        ):
            obs, _ = env.reset(options={"episodes": batch})
            nav.begin(obs, live)
            while not obs["done"].all():
                obs, *_ = env.step(nav.act(obs))
            for record, state in zip(env.trajectories(), nav.states, strict=True):
                if state.live:
                    yield record, state
    finally:
        nav.close()


def run_continuous(
    episodes: Sequence[Episode],
    maps: Callable[[tuple[str, int]], OccupancyMap],
    house: Callable[[str], House],
    client: ChatClient,
    config: LLMNavigatorConfig,
    ledger: Ledger | None = None,
    progress: bool = True,
) -> NavigatorRun:
    """The navigator on VLN-CE episodes in procedural houses: VLN-CE submission + summaries."""
    floors = {key: maps(key) for key in episode_floors(episodes)}
    b = min(client.config.concurrency, max(1, len(episodes)))
    env = ContinuousEnv(floors, episodes, batch_size=b, max_steps=LOW_LEVEL_STEPS)
    nav = LLMNavigator(config, client, HouseWorld(env, house, config), ledger)
    submission: dict[str, Any] = {}
    summaries: list[dict[str, Any]] = []
    for record, state in _drive(env, nav, episodes, b, progress):
        submission[record["instr_id"]] = vlnce_entries(record["trajectory"], state.stopped)
        summaries.append(state.summary())
    return NavigatorRun(submission, summaries)


def run_discrete(
    episodes: Sequence[Episode],
    scenes: Scenes,
    annotations: ObjectAnnotations | None,
    client: ChatClient,
    config: LLMNavigatorConfig,
    ledger: Ledger | None = None,
    progress: bool = True,
) -> NavigatorRun:
    """The navigator on R2R-style episodes over nav-graphs: R2R submission + summaries."""
    b = min(client.config.concurrency, max(1, len(episodes)))
    env = PanoramicEnv(scenes, episodes, batch_size=b, max_steps=config.max_steps + 1)
    nav = LLMNavigator(config, client, GraphWorld(env, annotations, config), ledger)
    submission: list[dict[str, Any]] = []
    summaries: list[dict[str, Any]] = []
    for record, state in _drive(env, nav, episodes, b, progress):
        submission.append(record)
        summaries.append(state.summary())
    return NavigatorRun(submission, summaries)
