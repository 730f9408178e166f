"""WorldConfig.goals_per_start: K goals per start pose, so that only the instruction tells them apart."""

from __future__ import annotations

import hashlib
import itertools
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from vlnkit.datasets import load_episodes, read_r2r_ce
from vlnkit.datasets.episode import Episode
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.worlds.build import build_world, config_digest
from vlnkit.worlds.config import WorldConfig
from vlnkit.worlds.groups import _far_set

# Short paths, as in experiments/intuit_world.py's worlds, keep the K = 3 draws feasible in small houses.
RANGES = {"min_edges": 2, "max_edges": 4, "min_length": 3.0, "max_length": 10.0}
PLAIN = WorldConfig(
    houses=3,
    seed=5,
    paths_per_house=4,
    features=False,
    **RANGES,  # type: ignore[arg-type]
    generator=GeneratorConfig(num_rooms=(3, 4)),
)
# Stairs in some houses: without the storey rule a path could leave its storey and R2R-CE drop it.
GROUPED = WorldConfig(
    houses=5,
    seed=2,
    paths_per_house=9,
    goals_per_start=3,
    features=False,
    val_seen_fraction=0.34,
    test_fraction=0.2,
    **RANGES,  # type: ignore[arg-type]
    generator=GeneratorConfig(second_storey_prob=0.6),
)
SEPARATION = 6.0  # 2 x the 3 m success radius


def _tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _build(config: WorldConfig, out: Path) -> Path:
    build_world(config, out, progress=False, log=lambda _: None)
    return out


@pytest.fixture(scope="module")
def grouped(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _build(GROUPED, tmp_path_factory.mktemp("grouped"))


def test_the_default_leaves_a_world_byte_identical(tmp_path: Path) -> None:
    # Pinned from the build before goals_per_start existed (git archive of 85edb8f, same config):
    # every file of the world, R2R, REVERIE, R2R-CE and world.json included. Regenerate only with a
    # WORLD_VERSION bump: print(_tree_digest(_build(PLAIN, tmp_path))).
    assert _tree_digest(_build(PLAIN, tmp_path / "w")) == "636c46c65378ebfd"
    explicit = WorldConfig.from_dict({**PLAIN.to_dict(), "goals_per_start": 1})
    assert "goals_per_start" not in PLAIN.to_dict() and config_digest(explicit) == config_digest(PLAIN)
    assert config_digest(WorldConfig()) == "edce1a092b12c317"  # tests/test_config_base.py's pin


def test_grouped_config_round_trips_and_is_another_world() -> None:
    assert GROUPED.to_dict()["goals_per_start"] == 3
    assert WorldConfig.from_dict(GROUPED.to_dict()) == GROUPED
    assert config_digest(GROUPED) != config_digest(
        WorldConfig.from_dict({**GROUPED.to_dict(), "goals_per_start": 1})
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"goals_per_start": 0}, "goals_per_start: expected a positive integer, got 0"),
        (
            {"goals_per_start": 4, "paths_per_house": 6},
            r"paths_per_house: expected a multiple of goals_per_start \(4\)",
        ),
    ],
)
def test_bad_group_settings_fail_before_work(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        WorldConfig(**kwargs)


def _groups(eps: list[Episode]) -> dict[tuple[str, str, float], list[Episode]]:
    by_pose: dict[tuple[str, str, float], list[Episode]] = defaultdict(list)
    for e in eps:
        by_pose[(e.scan, e.path[0], e.heading)].append(e)
    return by_pose


@pytest.mark.parametrize("split", ["train", "val_seen", "val_unseen"])
def test_each_start_pose_has_k_far_apart_goals(grouped: Path, split: str) -> None:
    scenes = Scenes(grouped / "connectivity", cache=False)
    eps = load_episodes(grouped / "r2r" / f"R2R_{split}.json")
    groups = _groups(eps)
    assert eps and len(groups) * 3 * 3 == len(eps)  # K = 3 paths of 3 instructions per start pose
    for (scan, _, _), members in groups.items():
        g = scenes[scan]
        goals = sorted({e.goal for e in members if e.goal})
        assert len(goals) == 3 and len({e.path_id for e in members}) == 3
        for a, b in itertools.combinations(goals, 2):  # straight line > 6 m: no stop scores for two goals
            assert np.linalg.norm(g.positions[g.idx(a)] - g.positions[g.idx(b)]) > SEPARATION
        assert all(2 <= len(e.path) - 1 <= 4 for e in members)
        assert len({e.instruction for e in members}) == len(members)


def test_path_ids_unique_and_val_seen_holds_whole_groups(grouped: Path) -> None:
    splits = {
        s: load_episodes(grouped / "r2r" / f"R2R_{s}.json") for s in ("train", "val_seen", "val_unseen")
    }
    ids = {s: {e.path_id for e in eps} for s, eps in splits.items()}
    assert sum(map(len, ids.values())) == len(set().union(*ids.values()))
    seen_starts = {(e.scan, e.path[0], e.heading) for e in splits["val_seen"]}
    assert seen_starts and not seen_starts & {(e.scan, e.path[0], e.heading) for e in splits["train"]}
    test = load_episodes(grouped / "r2r" / "R2R_test.json")  # start only: K episodes per start pose
    assert test and all(len(m) == 9 for m in _groups(test).values())


def test_r2r_ce_keeps_every_group_whole(grouped: Path) -> None:
    for split in ("train", "val_seen", "val_unseen"):
        r2r = load_episodes(grouped / "r2r" / f"R2R_{split}.json")
        ce = read_r2r_ce(
            grouped / "r2r_ce" / split / f"{split}.json.gz",
            gt_path=grouped / "r2r_ce" / split / f"{split}_gt.json.gz",
        )
        assert len(ce) == len(r2r) and len({e.instr_id for e in ce}) == len(ce)  # instr_id: episode_id
        poses: dict[tuple, set] = defaultdict(set)
        for e in ce:
            info = e.continuous
            assert info is not None
            poses[(e.scan, info.start_position, info.start_rotation)].add(info.goal_position)
        assert all(len(goals) == 3 for goals in poses.values())
        for goals in poses.values():
            assert all(math.dist(a, b) > SEPARATION for a, b in itertools.combinations(goals, 2))


def test_grouping_is_seeded(grouped: Path, tmp_path: Path) -> None:
    again = _build(GROUPED, tmp_path / "again")
    assert _tree_digest(again) == _tree_digest(grouped)
    other = _build(
        WorldConfig.from_dict({**GROUPED.to_dict(), "seed": 3, "continuous": False}), tmp_path / "other"
    )
    assert (other / "r2r" / "R2R_train.json").read_bytes() != (
        grouped / "r2r" / "R2R_train.json"
    ).read_bytes()


def test_far_set_finds_a_set_greedy_order_would_miss_and_skips_impossible_starts() -> None:
    # 0 is far from 1 only; 1, 2, 3 are pairwise far: trying 0 first must not block {1, 2, 3}.
    far = np.zeros((4, 4), bool)
    for a, b in [(0, 1), (1, 2), (1, 3), (2, 3)]:
        far[a, b] = far[b, a] = True
    assert _far_set([0, 1, 2, 3], far, 3) == (1, 2, 3)
    assert _far_set([0, 1, 2], far, 3) == ()  # fewer than K far-apart goals: the start is skipped
    assert _far_set([3, 0, 1], far, 2) == (3, 1)
