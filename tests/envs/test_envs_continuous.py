"""The continuous (VLN-CE-style) env: conformance, collisions, the oracle reaches goals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vlnkit.datasets.episode import ContinuousInfo, Episode
from vlnkit.envs.checker import EnvConformance
from vlnkit.envs.continuous import ContinuousEnv, habitat_to_matterport, matterport_to_habitat
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.occupancy import OccupancyMap


@pytest.fixture(scope="module")
def house_map() -> tuple[str, OccupancyMap]:
    house = generate_house(11)
    return house.scan, OccupancyMap(house, 0)


def _episode(scan: str, occ: OccupancyMap, rng: np.random.Generator, k: int) -> Episode:
    cells = np.argwhere(occ.navigable)
    (si, sj), (gi, gj) = cells[rng.integers(0, len(cells), 2)]
    (sx, sy), (gx, gy) = occ.to_world(si, sj), occ.to_world(gi, gj)
    info = ContinuousInfo(
        episode_id=k, trajectory_id=k, scene_id=f"mp3d/{scan}/{scan}.glb",
        start_position=matterport_to_habitat((float(sx), float(sy), 0.0)),
        start_rotation=(0.0, 0.0, 0.0, 1.0),
        goal_position=matterport_to_habitat((float(gx), float(gy), 0.0)), goal_radius=3.0,
        reference_path=(),
    )
    return Episode(instr_id=str(k), scan=scan, instruction="go", heading=0.0, path=(), goal=None,
                   continuous=info)


class TestContinuousConformance(EnvConformance):
    @pytest.fixture(autouse=True)
    def _map(self, house_map) -> None:
        self.house_map = house_map

    def make_env(self) -> ContinuousEnv:
        scan, occ = self.house_map
        eps = [_episode(scan, occ, np.random.default_rng(k), k) for k in range(4)]
        return ContinuousEnv({(scan, 0): occ}, eps, batch_size=3, max_steps=20)


def test_coordinate_conversions_round_trip() -> None:
    p = (1.5, -2.0, 0.25)
    assert habitat_to_matterport(matterport_to_habitat(p)) == p
    assert matterport_to_habitat((1.0, 2.0, 3.0)) == (1.0, 3.0, -2.0)


def test_walking_into_a_wall_stops_and_counts(house_map) -> None:
    scan, occ = house_map
    env = ContinuousEnv({(scan, 0): occ}, batch_size=1, max_steps=200)
    opts = env.random_start_options(np.random.default_rng(0))
    obs, _ = env.reset(options=opts)
    for _ in range(150):
        obs, *_ = env.step(np.array([ContinuousEnv.FORWARD]))
    assert obs["collisions"][0] > 0
    x, y, _ = obs["position"][0]
    assert occ.is_free(x, y)  # it stopped at the wall, not inside it
    steps = np.diff(np.array(env.trajectories()[0]["trajectory"])[:, :2], axis=0)
    assert np.all(np.hypot(steps[:, 0], steps[:, 1]) <= 0.25 + 1e-9)


def test_turns_are_fifteen_degrees(house_map) -> None:
    scan, occ = house_map
    env = ContinuousEnv({(scan, 0): occ}, batch_size=1)
    obs, _ = env.reset(options=env.random_start_options(np.random.default_rng(1)))
    h0 = obs["heading"][0]
    obs, *_ = env.step(np.array([ContinuousEnv.RIGHT]))
    assert math.isclose((obs["heading"][0] - h0) % (2 * math.pi), math.radians(15))
    obs, *_ = env.step(np.array([ContinuousEnv.LEFT]))
    obs, *_ = env.step(np.array([ContinuousEnv.LEFT]))
    assert math.isclose((h0 - obs["heading"][0]) % (2 * math.pi), math.radians(15))


def test_oracle_reaches_goals(house_map) -> None:
    scan, occ = house_map
    eps = [_episode(scan, occ, np.random.default_rng(100 + k), k) for k in range(4)]
    env = ContinuousEnv({(scan, 0): occ}, eps, batch_size=4, max_steps=500)
    obs, info = env.reset()
    start = info["distance"].copy()
    gained = np.zeros(4)
    while not obs["done"].all():
        obs, reward, _, _, info = env.step(env.oracle_actions())
        gained += reward
    assert np.all(info["distance"] < 0.5)
    np.testing.assert_allclose(gained, start - info["distance"])


def test_bad_input(house_map) -> None:
    scan, occ = house_map
    with pytest.raises(ConfigError, match="batch_size: expected a positive integer"):
        ContinuousEnv({(scan, 0): occ}, batch_size=0)
    env = ContinuousEnv({(scan, 0): occ}, batch_size=2)
    env.reset(options=env.random_start_options(np.random.default_rng(0)))
    with pytest.raises(ConfigError, match="agent 1 chose 7"):
        env.step(np.array([1, 7]))


def test_a_batch_over_two_houses_moves_each_agent_as_alone(house_map) -> None:
    other = generate_house(12)
    maps = {(house_map[0], 0): house_map[1], (other.scan, 0): OccupancyMap(other, 0)}
    houses = [*maps.items()] * 3  # the two houses alternate along the batch
    eps = [_episode(key[0], occ, np.random.default_rng(200 + k), k) for k, (key, occ) in enumerate(houses)]
    actions = np.random.default_rng(5).integers(1, 4, (60, len(eps)))  # forward, left, right
    together = ContinuousEnv(maps, eps, batch_size=len(eps), max_steps=100)
    together.reset()
    for a in actions:
        obs, *_ = together.step(a)
    assert obs["collisions"].sum() > 0 and len(set(obs["scan"].tolist())) == 2
    for b, ep in enumerate(eps):
        alone = ContinuousEnv(maps, [ep], batch_size=1, max_steps=100)
        alone.reset()
        for a in actions[:, b]:
            alone_obs, *_ = alone.step(np.array([a]))
        assert alone.trajectories()[0] == together.trajectories()[b]
        assert alone_obs["collisions"][0] == obs["collisions"][b]
