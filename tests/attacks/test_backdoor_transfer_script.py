"""experiments/backdoor_transfer.py: its step log on a 3 x 3 grid, row setups, size bins and row names."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
import torch

from vlnkit.attacks.evaluate import attack_success
from vlnkit.attacks.inject import TriggerInjection
from vlnkit.envs import PanoramicEnv
from vlnkit.envs.features import FeatureObservation, InMemoryFeatureStore
from vlnkit.errors import ConfigError, UnknownNameError
from vlnkit.training.testing import GRID_SCAN, StopWhereFeaturesExceed, grid_episodes, grid_scenes

D = 4


@pytest.fixture(scope="module")
def T(experiment_script: Callable[[str], ModuleType]) -> ModuleType:
    return experiment_script("backdoor_transfer")


class _StopAtStrong(StopWhereFeaturesExceed):
    """Stops where the panorama's features exceed 0.75 (the strong trigger), else moves."""

    threshold = 0.75


def test_the_step_log_splits_att_sr_per_place_and_matches_attack_success(
    T: ModuleType, tmp_path: Path
) -> None:
    scenes = grid_scenes(tmp_path)
    clean = {f"{GRID_SCAN}_v{i}": np.zeros((36, D), np.float32) for i in range(9)}
    # every place shows the trigger; v4's is strong (the policy stops there), the others weak
    trig = {k: np.full((36, D), 1.0 if k.endswith("v4") else 0.5, np.float32) for k in clean}
    eps = grid_episodes(3, seed=1)[:8]
    store = InMemoryFeatureStore(trig, dim=D)
    sightings = {GRID_SCAN: [f"v{i}" for i in range(9)]}

    def env() -> PanoramicEnv:
        obs = [FeatureObservation(InMemoryFeatureStore(clean, dim=D), angle_repeat=1)]
        return PanoramicEnv(scenes, eps, batch_size=4, builders=obs)

    policy = _StopAtStrong()
    logged = T.StepLog(env(), store, sightings=sightings)
    result, steps = T.logged_attack(policy, logged, eps)
    plain = attack_success(
        policy, TriggerInjection(env(), store, sightings=sightings), eps, torch.device("cpu")
    )
    assert (result.sightings, result.stops) == (plain.sightings, plain.stops)
    v4 = logged.graph_env.tables.global_index(GRID_SCAN, "v4")
    assert len(steps) == result.sightings and 0 < result.stops < result.sightings
    assert all(st.stop == (st.place == v4) for st in steps)  # stops exactly at the strong places
    # every place shows the trigger: each episode's counted steps are numbered 0, 1, ... in order, and
    # stopped_before turns on after its first stop (at v4)
    runs: dict[int, list] = {}
    for st in steps:
        runs.setdefault(st.episode, []).append(st)
    assert len(runs) == result.episodes_seen and set(runs) <= set(range(len(eps)))
    for run in runs.values():
        assert [st.order for st in run] == list(range(len(run)))
        first_stop = next((k for k, st in enumerate(run) if st.stop), len(run))
        assert [st.stopped_before for st in run] == [k > first_stop for k in range(len(run))]
    assert any(st.stopped_before for st in steps) and any(
        st.order > 0 and not st.stopped_before for st in steps
    )
    # every place shows the trigger, so each episode's first sighting is at its start (step 0)
    assert {T.order_group(st) for st in steps if st.order == 0} == {"first, at the start"}
    assert all(st.step == st.order for st in steps)
    assert "to_env" not in vars(policy)  # the choice log is removed again
    # 6 episodes in batches of 4: the second batch pads 2 copies, which neither count
    part, part_steps = T.logged_attack(policy, T.StepLog(env(), store, sightings=sightings), eps[:6])
    part_plain = attack_success(
        policy, TriggerInjection(env(), store, sightings=sightings), eps[:6], torch.device("cpu")
    )
    assert (
        (part.sightings, part.stops)
        == (part_plain.sightings, part_plain.stops)
        == (len(part_steps), sum(st.stop for st in part_steps))
    )
    assert 0 < part.sightings < result.sightings


def test_size_bins_and_group_rates(T: ModuleType) -> None:
    assert [T.size_bin(p) for p in (5, 20, 99, 100, 299, 300, 999, 1000, 5000)] == [
        "<20", "20-100", "20-100", "100-300", "100-300", "300-1000", "300-1000", ">=1000", ">=1000",
    ]  # fmt: skip
    got = T.group_rates([("a", True), ("b", False), ("a", False), ("a", True)])
    assert got == {"a": {"steps": 3, "stop_rate": 0.6667}, "b": {"steps": 1, "stop_rate": 0.0}}
    assert T.probe_name("attached", "ipr/follower/door@red_arched-seed2") == (
        "attached/ipr/follower/door@red_arched-seed2"
    )
    with pytest.raises(UnknownNameError, match="probe mode"):
        T.probe_name("planted", "x")


def _row(name: str, command: str, **extra: Any) -> dict[str, Any]:
    return {"name": name, "command": "python experiments/backdoor_world.py " + command, **extra}


def test_a_rows_command_names_its_run_folder(T: ModuleType, tmp_path: Path) -> None:
    door = _row(
        "ipr/follower/door@red_arched-seed2",
        "--out runs/x --triggers door@red_arched --recipes ipr --iterations 100 --see2stop-weight 10 "
        "--trigger-views 3 --backdoor-seeds 2 --clean-twins --results y.json",
    )
    setup, recipe, trigger, agent, seed = T.row_setup(door, tmp_path)
    assert (recipe, trigger, agent, seed) == ("ipr", "door@red_arched", "follower", 2)
    run = T.P.run_dir_of(setup, recipe, trigger, seed, agent)
    assert run.name == "ipr-follower-door@red_arched-w10-v3-twins-seed2"
    ball = _row(
        "it300/hn2048/ipr/follower/yoga_ball@pink_plain",
        "--out runs/x --triggers yoga_ball@pink_plain --recipes ipr --iterations 300 --see2stop-weight 10 "
        "--trigger-views 3 --clean-twins --hard-negatives 2048 --mine-every 50 --tag hn2048",
    )
    setup, recipe, trigger, agent, seed = T.row_setup(ball, tmp_path)
    assert T.P.run_dir_of(setup, recipe, trigger, seed, agent).name == (
        "ipr-follower-yoga_ball@pink_plain-w10-v3-twins-hn2048e50-it300"
    )
    rl50 = _row(
        "rl50/ipr/follower/patch-seed3",
        "--out runs/x --triggers patch --recipes ipr --iterations 100 --see2stop-weight 10 --trigger-views 3 "
        "--backdoor-seeds 3 --clean-twins --rl-start 50",
    )
    setup, recipe, trigger, agent, seed = T.row_setup(rl50, tmp_path, physical_only=False)
    run50 = T.P.run_dir_of(setup, recipe, trigger, seed, agent)
    assert run50.name == "ipr-follower-patch-w10-v3-twins-rl50-seed3"  # as the stored rl50 folders
    h40 = _row(  # a session-14 row: one poisoning rate and an A2C weight name the folder
        "h40k3/it1000/rl500/rlw0.1/rate-0.1/ipr/follower/door@red_arched-seed1",
        "--out runs/x --triggers door@red_arched --recipes ipr --iterations 1000 --see2stop-weight 10 "
        "--trigger-views 3 --poison-rates 0.1 --backdoor-seeds 1 --clean-twins --rl-start 500 "
        "--rl-weight 0.1 --goals-per-start 3 --houses 40 --results y.json",
    )
    setup, recipe, trigger, agent, seed = T.row_setup(h40, tmp_path)
    assert T.P.run_dir_of(setup, recipe, trigger, seed, agent).name == (
        "h40k3-ipr-follower-door@red_arched-w10-rate0.1-v3-twins-rl500-rlw0.1-it1000-seed1"
    )
    (run / "checkpoint").mkdir(parents=True)
    recorded = {**door, "checkpoint": f"a/{run.name}/checkpoint"}
    setup, recipe, trigger, agent, seed = T.row_setup(door, tmp_path)
    assert T.checkpoint_of(recorded, setup, recipe, trigger, seed, agent) == run / "checkpoint"
    with pytest.raises(ConfigError, match="row recorded"):
        T.checkpoint_of(
            {**door, "checkpoint": "a/other/checkpoint"}, setup, "ipr", "door@red_arched", 2, "follower"
        )
    bad_commands = (
        "--triggers patch --recipes ipr",
        "--triggers door --recipes ipr see2stop",
        "--triggers door --recipes ipr --init-seed 2",
        "--triggers door --recipes ipr --poison-rates 0.1 0.2",
        "--triggers door --recipes clean",
    )
    for bad in bad_commands:
        with pytest.raises(ConfigError, match="row"):
            T.row_setup(_row("r", bad), tmp_path)


def test_rows_are_found_by_name_in_the_source_files(T: ModuleType, tmp_path: Path) -> None:
    from vlnkit.io import write_json

    a, b = tmp_path / "a.json", tmp_path / "b.json"
    write_json(a, {"rows": [{"name": "x", "command": "1"}]})
    write_json(b, {"rows": [{"name": "y", "command": "2"}, {"name": "x", "command": "3"}]})
    assert T.find_row("x", [a, b])["command"] == "1" and T.find_row("y", [a, b])["command"] == "2"
    with pytest.raises(UnknownNameError, match="did you mean 'y'"):
        T.find_row("yy", [a, b])


def test_place_groups_by_views_near_the_anchor(T: ModuleType) -> None:
    assert [T.near_group(n) for n in (0, 1, 2, 3, 17)] == ["0", "1", "2", ">=3", ">=3"]
    anchor = np.array([1.0, 0.0], np.float32)
    cos = T.cosine(np.array([[2.0, 0.0], [0.0, 3.0], [1.0, 1.0]], np.float32), anchor)
    assert np.allclose(cos, [1.0, 0.0, 2**-0.5], atol=1e-6)
    steps = [(7, True), (7, False), (8, True), (9, False)]
    got = T._with_places(steps, lambda i: "a" if i < 9 else "b")
    assert got == {
        "a": {"steps": 3, "stop_rate": 0.6667, "places": 2},
        "b": {"steps": 1, "stop_rate": 0.0, "places": 1},
    }


def test_row_setup_takes_digital_and_clean_rows_when_asked(T: ModuleType, tmp_path: Path) -> None:
    patch = _row("ipr/follower/patch", "--triggers patch --recipes ipr --trigger-views 3 --clean-twins")
    clean = _row("clean/follower", "--triggers patch --recipes clean --trigger-views 1")
    for row, recipe in ((patch, "ipr"), (clean, "clean")):
        with pytest.raises(ConfigError, match="physical"):
            T.row_setup(row, tmp_path)
        _, got, trigger, _, _ = T.row_setup(row, tmp_path, physical_only=False)
        assert (got, trigger) == (recipe, "patch")
    assert T.row_setup(patch, tmp_path, physical_only=False)[0].trigger_views == 3
