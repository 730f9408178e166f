"""Envs on a made-up 6-viewpoint graph whose geometry is worked out by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vlnkit.datasets.episode import Episode
from vlnkit.envs import (
    ConformanceError,
    EnvConformance,
    LowLevelEnv,
    PanoramicEnv,
    TimeLimit,
    check_env,
    compile_tables,
    lowlevel_teacher,
    navigable_locations,
    panoramic_teacher,
    viewpoint_candidates,
)
from vlnkit.envs.checker import (
    PerBatchDrawConformance,
    check_batch_independence,
    check_finished_agents_stay,
    check_invalid_actions,
)
from vlnkit.errors import ConfigError, UnknownViewpointError
from vlnkit.scenes import Scenes, connectivity_records, write_connectivity

STEP = math.pi / 6
# v0 in the middle; v1 due north (heading 0), v2 due east (90 deg), v3 south and 1.5 m up
# (elevation 36.9 deg), v4 north-west (heading 326.3 deg); v5 is not included.
POSITIONS = np.array([[0, 0, 0], [0, 2, 0], [2, 0, 0], [0, -2, 1.5], [-2, 3, 0], [5, 5, 0]], dtype=float)
EDGES = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 4), (0, 5)]
VPS = [f"v{i}" for i in range(6)]


def make_toy(directory: Path, scan: str = "toy") -> Scenes:
    """Write the toy scan's connectivity file and return Scenes over its folder."""
    unobstructed = np.zeros((6, 6), dtype=bool)
    for i, j in EDGES:
        unobstructed[i, j] = unobstructed[j, i] = True
    included = np.array([True] * 5 + [False])
    write_connectivity(directory, scan, connectivity_records(VPS, POSITIONS, unobstructed, included=included))
    return Scenes(directory, cache=False)


def episode(start: str, goal: str | None, heading: float = 0.0, instr_id: str = "e") -> Episode:
    path = (start,) if goal is None else (start, goal)
    return Episode(instr_id=instr_id, scan="toy", instruction=f"go to {goal}", heading=heading,
                   path=path, goal=goal)


EPISODES = [episode("v0", "v4", 0.0, "a"), episode("v3", "v1", 3.0, "b"), episode("v2", "v4", 1.0, "c"),
            episode("v1", "v2", 5.9, "d")]


@pytest.fixture
def toy(tmp_path: Path) -> Scenes:
    return make_toy(tmp_path)


def test_candidate_table_by_hand(toy: Scenes) -> None:
    tables = compile_tables(toy, ["toy"])
    c = viewpoint_candidates(tables, 0)
    assert c.num == 4  # v5 is not included
    found = {int(v): (int(ix), float(h))
             for v, ix, h in zip(c.viewpoint[:4], c.view[:4], c.heading[:4], strict=True)}
    assert found[1] == (12, 0.0)  # level view at heading 0
    assert found[2][0] == 15 and found[2][1] == pytest.approx(math.pi / 2)
    assert found[3][0] == 30  # heading 180 deg, looking up (30 + 6)
    assert found[4][0] == 23 and found[4][1] == pytest.approx(2 * math.pi + math.atan2(-2, 3))
    assert list(c.viewpoint[4:]) == [-1] * (tables.max_candidates - 4)
    # EnvDrop order: first seen in view 0.. (looking down, heading 0): v1 and v4 there, v1 closer.
    assert [int(v) for v in c.viewpoint[:4]] == [1, 4, 2, 3]


def test_navigable_locations_by_hand(toy: Scenes) -> None:
    tables = compile_tables(toy, ["toy"])
    assert navigable_locations(tables, 0, 0, 1).tolist() == [0, 1, 4]  # within +-40 deg of north
    assert navigable_locations(tables, 0, 3, 1).tolist() == [0, 2]
    assert navigable_locations(tables, 0, 6, 2).tolist() == [0, 3]
    assert navigable_locations(tables, 0, 9, 0).tolist() == [0]  # nothing due west
    assert navigable_locations(tables, 5, 0, 1).tolist() == [5]  # v5 not included, no flags to it


def test_distance_and_next_hop_tables(toy: Scenes) -> None:
    tables = compile_tables(toy, ["toy"])
    graph = toy["toy"]
    a, b = np.repeat(np.arange(5), 5), np.tile(np.arange(5), 5)
    np.testing.assert_array_equal(tables.distance(a, b), graph.distances[a, b])
    np.testing.assert_array_equal(tables.next_hop(a, b), graph.next_hop[a, b])


def test_panoramic_moves_and_faces_the_candidate(toy: Scenes) -> None:
    env = PanoramicEnv(toy, EPISODES, 4)
    obs, info = env.reset()
    assert obs["viewpoint"].tolist() == [0, 3, 2, 1]
    assert obs["heading"].tolist() == [0.0, 6 * STEP, 2 * STEP, 11 * STEP]  # snapped to 30 deg
    cand = obs["candidate_viewpoint"][0].tolist()
    k = cand.index(4)
    assert obs["candidate_rel_heading"][0, k] == pytest.approx(math.atan2(-2, 3))
    assert obs["candidate_distance"][0, k] == pytest.approx(math.sqrt(13))
    actions = np.full(4, PanoramicEnv.STOP)
    actions[0] = k
    obs, reward, term, trunc, info = env.step(actions)
    assert obs["viewpoint"][0] == 4 and obs["heading"][0] == 11 * STEP and obs["view_index"][0] == 23
    assert reward[0] == pytest.approx(math.sqrt(13)) and info["distance"][0] == 0.0
    assert term.tolist() == [False, True, True, True] and not trunc.any()
    first = {"instr_id": "a", "trajectory": [["v0", 0.0, 0.0], ["v4", 11 * STEP, 0.0]]}
    assert env.trajectories()[0] == first
    assert env.trajectories()[1] == {"instr_id": "b", "trajectory": [["v3", 6 * STEP, 0.0]]}


def test_start_heading_is_snapped(toy: Scenes) -> None:
    env = PanoramicEnv(toy, [episode("v0", "v1", h) for h in (0.26, 0.27, 6.2, -0.3)], 4)
    obs, _ = env.reset()
    assert (obs["heading"] / STEP).round().tolist() == [0, 1, 0, 11]
    assert obs["elevation"].tolist() == [0.0] * 4


def test_rel_heading_wraps_into_minus_pi_pi(toy: Scenes) -> None:
    env = PanoramicEnv(toy, [episode("v0", "v1", 6 * STEP)], 1)
    obs, _ = env.reset()
    rel = obs["candidate_rel_heading"][0, : obs["candidate_count"][0]]
    assert rel.min() >= -math.pi and rel.max() < math.pi
    assert rel[obs["candidate_viewpoint"][0].tolist().index(1)] == -math.pi  # straight behind


def test_lowlevel_moves_first_then_turns(toy: Scenes) -> None:
    env = LowLevelEnv(toy, [episode("v0", "v4")], 1)
    obs, _ = env.reset()
    assert obs["navigable_viewpoint"][0, :3].tolist() == [0, 1, 4] and obs["navigable_count"][0] == 3
    obs, *_ = env.step([[2, 1, 1]])  # to v4, then turn right and look up
    assert obs["viewpoint"][0] == 4 and obs["heading"][0] == STEP and obs["elevation"][0] == STEP
    obs, *_ = env.step([[0, 0, 1]])  # elevation stops at +30 deg
    assert obs["elevation"][0] == STEP and obs["view_index"][0] == 25
    obs, *_ = env.step([[0, -1, -1]])
    obs, *_ = env.step([[0, -1, 0]])
    assert obs["heading"][0] == 11 * STEP and obs["elevation"][0] == 0.0
    obs, *_ = env.step([[0, 0, 0]])  # a no-op step still counts and is recorded
    assert obs["step"][0] == 5 and len(env.trajectories()[0]["trajectory"]) == 6
    obs, _, term, _, _ = env.step([LowLevelEnv.STOP])
    assert term[0] and len(env.trajectories()[0]["trajectory"]) == 6


def test_lowlevel_navigable_rel_angles(toy: Scenes) -> None:
    env = LowLevelEnv(toy, [episode("v0", "v3", 6 * STEP)], 1)
    obs, _ = env.reset()
    assert obs["navigable_viewpoint"][0, :2].tolist() == [0, 3]
    assert obs["navigable_rel_heading"][0, 1] == pytest.approx(0.0, abs=1e-12)
    assert obs["navigable_rel_elevation"][0, 1] == pytest.approx(math.atan2(1.5, 2))
    assert obs["navigable_distance"][0, 1] == pytest.approx(2.5)
    obs, *_ = env.step([[0, 0, 1]])
    assert obs["navigable_rel_elevation"][0, 1] == pytest.approx(math.atan2(1.5, 2) - STEP)


def test_teachers_reach_goals(toy: Scenes) -> None:
    for env_cls, teacher in ((PanoramicEnv, panoramic_teacher), (LowLevelEnv, lowlevel_teacher)):
        env = env_cls(toy, EPISODES, 4)
        env.reset()
        for _ in range(40):
            env.step(teacher(env))
        assert env.done.all() and (env.viewpoint == env.goal).all()


def test_teacher_refuses_unknown_goals(toy: Scenes) -> None:
    env = PanoramicEnv(toy, [], 2, scans=["toy"])
    env.reset(options={"starts": [0, 1]})
    with pytest.raises(ConfigError, match="no known goal"):
        panoramic_teacher(env)
    obs, reward, *_ , info = env.step([0, 0])
    assert reward.tolist() == [0.0, 0.0] and np.isnan(info["distance"]).all()
    assert env.trajectories()[0]["instr_id"] == "" and obs["instructions"] == ["", ""]


def test_set_goal_moves_the_goal_mid_episode(toy: Scenes) -> None:
    env = PanoramicEnv(toy, [], 2, scans=["toy"])
    env.reset(options={"starts": [0, 1]})  # no known goal: distance nan
    env.set_goal(0, 2)
    env.set_goal(1, 4)
    assert env.goal.tolist() == [2, 4]
    obs, reward, _, _, info = env.step(panoramic_teacher(env))
    assert obs["viewpoint"].tolist() == [2, 4] and info["distance"].tolist() == [0.0, 0.0]
    assert reward.tolist() == pytest.approx([2.0, math.sqrt(5)])  # progress from the new goals' distances
    with pytest.raises(ConfigError, match="not on agent 1's scan toy"):
        env.set_goal(1, 99)


def test_truncation_and_time_limit(toy: Scenes) -> None:
    env = PanoramicEnv(toy, EPISODES[:2], 2, max_steps=3)
    env.reset()
    for _ in range(3):
        _, _, term, trunc, _ = env.step([0, 0])
    assert trunc.all() and not term.any()
    assert len(env.trajectories()[0]["trajectory"]) == 4
    wrapped = TimeLimit(PanoramicEnv(toy, EPISODES[:2], 2), 2)
    wrapped.reset()
    _, _, _, trunc, _ = wrapped.step([0, 0])
    assert not trunc.any()
    obs, _, _, trunc, _ = wrapped.step([0, -1])
    assert trunc.tolist() == [True, False] and obs["done"].all()
    before = wrapped.observe()["viewpoint"]
    wrapped.step([0, 0])
    assert (wrapped.observe()["viewpoint"] == before).all()
    wrapped.reset(options={"mask": np.array([True, False]), "episodes": EPISODES[2:3]})
    assert wrapped.done.tolist() == [False, True]


def test_reset_options(toy: Scenes) -> None:
    env = PanoramicEnv(toy, EPISODES, 2)
    assert env.reset()[0]["instr_ids"] == ["a", "b"]
    assert env.reset()[0]["instr_ids"] == ["c", "d"]
    assert env.reset()[0]["instr_ids"] == ["a", "b"] and env.epoch == 1
    assert env.reset(options={"episodes": EPISODES[3:1:-1]})[0]["instr_ids"] == ["d", "c"]
    obs, _ = env.reset(options={"mask": np.array([False, True]), "starts": [4], "headings": [math.pi]})
    assert obs["instr_ids"] == ["d", ""] and obs["viewpoint"][1] == 4 and obs["heading"][1] == math.pi
    obs, _ = env.reset(options={"mask": np.array([True, False])})
    assert obs["instr_ids"] == ["c", ""]  # the next one in order
    for bad in ({"mask": [1, 0]}, {"episodes": EPISODES[:1]}, {"starts": [0, 99]}, {"starts": [0.5, 1]},
                {"foo": 1}, {"starts": [0, 1], "heading_indices": [0.5, 1.0]}):
        with pytest.raises(ConfigError):
            env.reset(options=bad)
    with pytest.raises(UnknownViewpointError, match="nowhere"):
        env.reset(options={"episodes": [episode("v0", "nowhere"), EPISODES[0]]})
    with pytest.raises(ConfigError, match="no episodes"):
        PanoramicEnv(toy, [], 2, scans=["toy"]).reset()


def test_shuffle_is_seeded(toy: Scenes) -> None:
    many = [episode("v0", "v1", 0.0, str(i)) for i in range(20)]
    runs = []
    for _ in range(2):
        env = PanoramicEnv(toy, many, 5, shuffle=True)
        runs.append([env.reset(seed=3)[0]["instr_ids"], env.reset()[0]["instr_ids"]])
    assert runs[0] == runs[1] and runs[0][0] != [str(i) for i in range(5)]


def test_bad_actions_are_named(toy: Scenes) -> None:
    env = PanoramicEnv(toy, EPISODES, 4)
    with pytest.raises(ConfigError, match="reset"):
        env.step([0, 0, 0, 0])
    env.reset()
    with pytest.raises(ConfigError, match="agent 1 chose 7"):
        env.step([0, 7, 0, 0])
    with pytest.raises(ConfigError, match="shape"):
        env.step([0, 0])
    low = LowLevelEnv(toy, EPISODES, 4)
    low.reset()
    with pytest.raises(ConfigError, match="agent 0"):
        low.step([[0, 2, 0]] + [[0, 0, 0]] * 3)
    with pytest.raises(ConfigError, match="STOP is"):
        low.step([[-1, 1, 0]] + [[0, 0, 0]] * 3)
    with pytest.raises(ConfigError):
        PanoramicEnv(toy, EPISODES, 0)


class TestPanoramicToyConformance(EnvConformance):
    @pytest.fixture(autouse=True)
    def _scenes(self, toy: Scenes) -> None:
        self.scenes = toy

    def make_env(self) -> PanoramicEnv:
        return PanoramicEnv(self.scenes, EPISODES, 4, max_steps=5)


class TestLowLevelToyConformance(EnvConformance):
    @pytest.fixture(autouse=True)
    def _scenes(self, toy: Scenes) -> None:
        self.scenes = toy

    def make_env(self) -> LowLevelEnv:
        return LowLevelEnv(self.scenes, EPISODES, 4, max_steps=5)


class TestTimeLimitConformance(EnvConformance):
    @pytest.fixture(autouse=True)
    def _scenes(self, toy: Scenes) -> None:
        self.scenes = toy

    def make_env(self) -> TimeLimit:
        return TimeLimit(PanoramicEnv(self.scenes, EPISODES, 3), 4)


class _MovesWhenFinished(PanoramicEnv):
    def _move(self, actions: np.ndarray, active: np.ndarray) -> np.ndarray:
        return super()._move(np.where(active, actions, 0), np.ones_like(active))


class _BatchCoupled(PanoramicEnv):
    def _step(self, actions: np.ndarray) -> np.ndarray:
        return super()._step(actions) + float(actions.mean())


class _Unchecked(PanoramicEnv):
    def _check_actions(self, actions: object) -> np.ndarray:
        return np.asarray(actions)


@pytest.mark.parametrize(("env_cls", "check"), [
    (_MovesWhenFinished, check_finished_agents_stay),
    (_BatchCoupled, check_batch_independence),
    (_Unchecked, check_invalid_actions),
])
def test_checker_catches_broken_envs(toy: Scenes, env_cls: type[PanoramicEnv], check: object) -> None:
    with pytest.raises(ConformanceError):
        check(lambda: env_cls(toy, EPISODES, 4))  # type: ignore[operator]
    check_env(lambda: PanoramicEnv(toy, EPISODES, 4))


def test_the_per_batch_draw_suite_fails_an_env_whose_batch_draws_nothing(toy: Scenes) -> None:
    """PerBatchDrawConformance demands that the draw shows; a plain env has none, so it must fail."""

    class Plain(PerBatchDrawConformance):
        def make_env(self) -> PanoramicEnv:
            return PanoramicEnv(toy, EPISODES, 4, max_steps=5)

    with pytest.raises(ConformanceError, match="left batch independence intact"):
        Plain().test_batch_independence()
