"""The baseline agents of Anderson et al. (2018), "Vision-and-Language Navigation", Sec. 5.

All three act in MatterSim's low-level action space (``LowLevelEnv``), like the originals:
- Stop: stops at once.
- Shortest: follows the shortest-path oracle (turn toward the next viewpoint, then move).
- Random: turns to a uniformly random heading (0-11 right turns of 30 deg), then moves forward
  up to 5 times (to ``navigableLocations[1]``, the neighbour nearest the view centre),
  turning right instead whenever no neighbour is ahead; the episode is capped at 30 actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vlnkit.agents.base import Agent, Observations
from vlnkit.agents.rollout import rollout
from vlnkit.datasets.episode import Episode
from vlnkit.envs import LowLevelEnv, lowlevel_teacher
from vlnkit.errors import UnknownNameError
from vlnkit.scenes import Scenes

FORWARD, TURN_RIGHT = (1, 0, 0), (0, 1, 0)
RANDOM_MAX_FORWARD = 5  # forward moves before the random agent stops
BASELINE_MAX_STEPS = 30  # actions per episode, the original rollout's loop bound


class StopAgent:
    """Stops immediately: its trajectory is the start viewpoint alone."""

    def begin(self, observations: Observations) -> None:
        """Nothing to set up."""

    def act(self, observations: Observations) -> np.ndarray:
        """STOP for every agent."""
        return np.tile(LowLevelEnv.STOP, (len(observations["viewpoint"]), 1))


class ShortestAgent:
    """Follows the low-level shortest-path oracle of the env it is given (a privileged agent)."""

    def __init__(self, env: LowLevelEnv) -> None:
        self.env = env

    def begin(self, observations: Observations) -> None:
        """Nothing to set up."""

    def act(self, observations: Observations) -> np.ndarray:
        """The oracle's next action for each agent."""
        return lowlevel_teacher(self.env)


class RandomAgent:
    """Random heading, then up to five forward moves (Anderson et al. 2018's random baseline)."""

    def __init__(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.steps = np.zeros(0, dtype=np.int64)

    def begin(self, observations: Observations) -> None:
        """Draw each agent's number of initial right turns: steps start at -11..0."""
        self.steps = self.rng.integers(-11, 1, size=len(observations["viewpoint"]))

    def act(self, observations: Observations) -> np.ndarray:
        """Turn while steps < 0, then forward when a neighbour is ahead, STOP after 5 moves."""
        turning = self.steps < 0  # (B,)
        ahead = observations["navigable_count"] > 1  # (B,)
        forward = ~turning & ahead & (self.steps < RANDOM_MAX_FORWARD)  # (B,)
        actions = np.where(forward[:, None], FORWARD, TURN_RIGHT)  # (B, 3)
        actions[self.steps >= RANDOM_MAX_FORWARD] = LowLevelEnv.STOP
        self.steps = self.steps + (turning | forward)
        return actions


BASELINES = ("stop", "shortest", "random")


def make_baseline(name: str, env: LowLevelEnv, seed: int | None = None) -> Agent:
    """A baseline agent by name."""
    if name == "stop":
        return StopAgent()
    if name == "shortest":
        return ShortestAgent(env)
    if name == "random":
        return RandomAgent(seed)
    raise UnknownNameError("baseline agent", name, BASELINES)


def run_baseline(
    name: str, episodes: Sequence[Episode], scenes: Scenes, *, seed: int | None = 0, batch_size: int = 64
) -> list[dict[str, Any]]:
    """Roll a baseline out over every episode; the trajectories in the submission format."""
    if name not in BASELINES:
        raise UnknownNameError("baseline agent", name, BASELINES)
    max_steps = 4 * BASELINE_MAX_STEPS if name == "shortest" else BASELINE_MAX_STEPS
    env = LowLevelEnv(scenes, episodes, batch_size=min(batch_size, max(1, len(episodes))),
                      max_steps=max_steps)
    return rollout(env, make_baseline(name, env, seed), episodes)
