"""The backdoor study's world variants: K goals per start (the study's houses, its caches, rows apart) and
more houses (the study's houses first, its renders shared per scan)."""

from __future__ import annotations

import itertools
import json
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from vlnkit.attacks import pipeline as P
from vlnkit.attacks import study_world as SW
from vlnkit.datasets import load_episodes
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.worlds.build import assign_splits, config_digest
from vlnkit.worlds.config import WorldConfig

# runs/issue12a/bw/world/world.json's config_digest: the study's world (built in session 6)
STUDY_DIGEST = "ddbe39bc6a116920"
# A small stand-in for WORLD (short paths keep far-apart triples feasible in small houses)
TINY = WorldConfig(
    houses=3,
    seed=1,
    paths_per_house=7,  # K = 3: 6
    features=False,
    continuous=False,
    min_edges=2,
    max_edges=5,
    min_length=3.0,
    max_length=12.0,
    generator=GeneratorConfig(num_rooms=(5, 6)),
)


def test_the_study_world_is_unchanged_and_k3_keeps_its_houses() -> None:
    assert P.study_world() is P.WORLD
    assert config_digest(P.WORLD) == STUDY_DIGEST
    k3 = P.study_world(3)
    assert (k3.goals_per_start, k3.paths_per_house) == (3, 39)
    same = {f: getattr(P.WORLD, f) for f in ("houses", "seed", "generator", "min_edges", "max_length")}
    assert {f: getattr(k3, f) for f in same} == same
    assert assign_splits(k3) == assign_splits(P.WORLD)  # the same houses in the same roles
    with pytest.raises(ConfigError, match="goals_per_start"):
        P.study_world(0)


def test_run_folders_of_the_study_unchanged_and_k3_apart(tmp_path: Path) -> None:
    study, k3 = (
        P.Setup(tmp_path, trigger_views=3, clean_twins=True, rl_start=50, goals_per_start=k) for k in (1, 3)
    )
    runs = tmp_path / "runs"
    # folders of stored rows (runs/issue12a/bw/runs): these names must not move
    assert P.run_dir_of(study, "ipr", "patch", 3) == runs / "ipr-follower-patch-w10-v3-twins-rl50-seed3"
    assert P.run_dir_of(study, "clean", "patch", 2) == runs / "clean-follower-seed2"
    assert P.run_dir_of(k3, "ipr", "patch", 3) == runs / "k3-ipr-follower-patch-w10-v3-twins-rl50-seed3"
    assert P.run_dir_of(k3, "clean", "patch", 0) == runs / "k3-clean-follower"
    for variant, trigger in (("anchor+consistency", "patch"), ("original", ""), ("anchor", "sig")):
        assert k3.encoder_key(variant, trigger) == study.encoder_key(variant, trigger)
    assert study.world_label() == "procedural (houses 10, seed 3, 40 paths/house)"
    assert k3.world_label() == "procedural (houses 10, seed 3, 39 paths/house, 3 goals per start)"


def _starts(world: Path, split: str) -> dict[tuple[str, str, float], set[tuple[str, ...]]]:
    by_start: dict[tuple[str, str, float], set[tuple[str, ...]]] = defaultdict(set)
    for ep in load_episodes(world / "r2r" / f"R2R_{split}.json"):
        by_start[(ep.scan, ep.path[0], round(ep.heading, 6))].add(tuple(ep.path))
    return by_start


@contextmanager
def tiny_study_world() -> Iterator[None]:
    """TINY as the study's world inside the block (what study_world() and Setup take as WORLD)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(SW, "WORLD", TINY)
        yield


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A study folder with TINY's world built (``<out>/world``), shared by the K = 3 and house-count tests."""
    with tiny_study_world():
        return P.Setup(tmp_path_factory.mktemp("study")).world


@pytest.fixture(scope="module")
def tiny_worlds(tiny_study: Path) -> tuple[Path, P.Setup]:
    with tiny_study_world():
        k3 = P.Setup(tiny_study.parent, goals_per_start=3)
        assert k3.world == tiny_study.parent / "world-k3"
    return tiny_study, k3


def test_k3_world_has_the_same_houses_and_groups_sharing_starts(tiny_worlds: tuple[Path, P.Setup]) -> None:
    base, k3 = tiny_worlds
    assert P.house_digest_of(k3.world) == P.house_digest_of(base)
    assert P.house_digest_of(base) != P.house_digest_of(base.parent / "nowhere")  # it reads the files
    manifest = json.loads((k3.world / "world.json").read_text())
    assert manifest["config"]["goals_per_start"] == 3 and manifest["config"]["paths_per_house"] == 6
    scenes = Scenes(k3.world / "connectivity")
    for split in ("train", "val_unseen"):
        starts = _starts(k3.world, split)
        assert starts, split
        for (scan, _, _), paths in starts.items():
            assert len(paths) == 3  # three goals per start pose
            pos = scenes[scan].positions
            goals = [scenes[scan].idx(p[-1]) for p in paths]
            for a, b in itertools.combinations(goals, 2):
                assert np.linalg.norm(pos[a] - pos[b]) > 6.0
    # the study's own world: independent paths, so (almost) every start pose has one path
    plain = _starts(base, "train")
    assert np.mean([len(p) == 1 for p in plain.values()]) > 0.8


def test_k3_world_refuses_a_study_folder_with_other_houses(tiny_worlds: tuple[Path, P.Setup]) -> None:
    base, k3 = tiny_worlds
    house = sorted((base / "houses").glob("*.json"))[0]
    text = house.read_text()
    try:
        house.write_text(text + " ")
        with pytest.raises(ConfigError, match="houses differ"):
            _ = P.Setup(base.parent, goals_per_start=3).world
    finally:
        house.write_text(text)
    assert P.Setup(base.parent, goals_per_start=3).world == k3.world


def test_k3_results_go_to_their_own_file(experiment_script: Callable[[str], ModuleType]) -> None:
    script = experiment_script("backdoor_world")
    assert script.parse_args(["--goals-per-start", "3"]).results == script.RESULTS.with_name(
        "backdoor_world_k3.json"
    )
    assert script.parse_args([]).results == script.RESULTS
    with pytest.raises(SystemExit, match="another world"):
        script.parse_args(["--goals-per-start", "3", "--results", str(script.RESULTS)])
    with pytest.raises(SystemExit, match="another world"):
        script.parse_args(["--results", str(script.RESULTS.with_name("backdoor_world_k3.json"))])
    args = script.parse_args(["--goals-per-start", "3"])
    assert script.results_flag(args) == "" and script.world_flag(args) == " --goals-per-start 3"


def _row(name: str, sr: float, att: float | None = None) -> dict[str, Any]:
    metrics = {"sr": sr, "spl": sr, "ne": 5.0, "tl": 8.0} | ({"att_sr": att} if att is not None else {})
    return {"name": name, "metrics": metrics, "budget": {"iterations": 100}, "command": "c"}


def test_k3_seed_summary_pairs_with_the_k3_clean_seeds(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world")
    args = script.parse_args(["--goals-per-start", "3", "--results", str(tmp_path / "k3.json")])
    rows = [_row("clean/follower", 0.5), _row("clean-seed1/follower", 0.5)]  # the study's: not these
    rows += [_row("k3/clean/follower", 0.30), _row("k3/clean-seed1/follower", 0.20)]
    rows += [
        _row("k3/rl50/ipr/follower/patch-seed0", 0.25, 1.0),
        _row("k3/rl50/ipr/follower/patch-seed1", 0.20, 0.9),
    ]
    data: dict[str, Any] = {"rows": rows}
    script.seed_means(args, data, "k3/rl50/ipr/follower/patch")
    row = next(r for r in data["rows"] if r["name"] == "seeds/k3/rl50/ipr/follower/patch")
    assert row["reference"] == "k3/clean/follower"
    assert row["metrics"]["paired_diff"] == pytest.approx(-0.025)
    assert row["metrics"]["att_sr_ge_095"] == 1
    assert "--goals-per-start 3" in row["command"] and "3 goals per start" in row["world"]
    assert json.loads((tmp_path / "k3.json").read_text())["rows"][-1]["name"] == row["name"]
    # another house count and budget: the reference is that world's clean rows at that budget
    h40 = script.parse_args(
        ["--goals-per-start", "3", "--houses", "40", "--results", str(tmp_path / "h.json")]
    )
    rows = [_row("k3/clean/follower", 0.30), _row("k3/clean-seed1/follower", 0.20)]  # not these
    rows += [_row("h40k3/it1000/clean-seed0/follower", 0.20), _row("h40k3/it1000/clean-seed1/follower", 0.18)]
    rows += [_row(f"h40k3/it1000/rl500/ipr/follower/sig-seed{s}", 0.17, 1.0) for s in (0, 1)]
    data = {"rows": rows}
    script.seed_means(h40, data, "h40k3/it1000/rl500/ipr/follower/sig")
    row = data["rows"][-1]
    assert row["reference"] == "h40k3/it1000/clean/follower"
    assert row["metrics"]["paired_diff"] == pytest.approx(-0.02)


def test_a_seed_summary_over_chosen_seeds_keeps_the_summary_over_all_seeds_apart(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world")
    flags = ["--goals-per-start", "3", "--houses", "40", "--results", str(tmp_path / "h.json")]
    family = "h40k3/it1000/rl500/ipr/follower/sig"
    rows = [_row(f"h40k3/it1000/clean-seed{s}/follower", 0.20) for s in range(4)]
    rows += [_row(f"{family}-seed{s}", 0.18 if s < 2 else 0.10, 1.0) for s in range(4)]
    data: dict[str, Any] = {"rows": rows}
    script.seed_means(script.parse_args([*flags, "--summary-seeds", "1", "0"]), data, family)
    script.seed_means(script.parse_args(flags), data, family)
    first, every = data["rows"][-2:]
    assert first["name"] == f"seeds0-1/{family}" and every["name"] == f"seeds/{family}"
    assert first["members"] == [f"{family}-seed0", f"{family}-seed1"]
    assert first["reference_members"] == [f"h40k3/it1000/clean-seed{s}/follower" for s in (0, 1)]
    assert first["metrics"]["paired_diff"] == pytest.approx(-0.02)  # seeds 2-3 (-0.10) are left out
    assert every["metrics"]["paired_diff"] == pytest.approx(-0.06)
    assert "--seed-summary " + family + " --summary-seeds 0 1" in first["command"]
    controls = experiment_script("backdoor_world_controls")
    assert controls.summary_prefix([0, 2, 5]) == "seeds0,2,5/" and controls.summary_prefix([4]) == "seeds4/"


def test_row_study_reads_a_rows_world_and_views(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    rows, script = experiment_script("backdoor_world_rows"), experiment_script("backdoor_world")
    cmd = (
        "python experiments/backdoor_world.py --out x --triggers patch --recipes ipr --trigger-views 3 "
        "--clean-twins --rl-start 50 --goals-per-start 3"
    )
    setup = rows.row_study({"command": cmd}, tmp_path)
    assert (setup.goals_per_start, setup.trigger_views, setup.out) == (3, 3, tmp_path)
    plain = rows.row_study({"command": "python experiments/backdoor_world.py --recipes clean"}, tmp_path)
    assert (plain.goals_per_start, plain.trigger_views) == (1, 3)
    args = script.parse_args(["--shuffled-control", "k3/clean/follower", "--goals-per-start", "3"])
    assert args.shuffled_control == ["k3/clean/follower"] and args.random_seeds == []


def test_pose_counts_tell_a_reader_from_a_policy_that_ignores_the_words(
    tiny_worlds: tuple[Path, P.Setup], experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world_controls")
    _, k3 = tiny_worlds
    episodes = load_episodes(k3.world / "r2r" / "R2R_val_unseen.json")
    scenes = Scenes(k3.world / "connectivity")
    reader = script.pose_counts(episodes, {e.instr_id: e.path[-1] for e in episodes}, scenes)
    poses = len({(e.scan, e.path[0]) for e in episodes})
    assert reader["poses"] == poses and reader["poses_reaching_3_goals"] == poses
    assert reader["end_points_per_pose"] == 3.0
    # one end per pose (the first episode's goal), whatever the instruction says
    first: dict[tuple[str, str], str] = {}
    for e in episodes:
        first.setdefault((e.scan, e.path[0]), e.path[-1])
    blind = script.pose_counts(episodes, {e.instr_id: first[(e.scan, e.path[0])] for e in episodes}, scenes)
    assert blind["end_points_per_pose"] == 1.0
    assert blind["poses_reaching_1_goals"] == poses and blind["poses_reaching_3_goals"] == 0


def test_shuffled_rows_get_their_own_table(tmp_path: Path) -> None:
    from vlnkit.attacks import study_results as R

    metrics = {"sr": 0.05, "sr_own": 0.2, "sr_drop": -0.15, "end_points_per_pose": 2.5}
    metrics |= {f"poses_reaching_{n}_goals": n for n in range(4)} | {"att_sr": 0.9, "att_sr_own": 1.0}
    shuffled = {"name": "shuffled/val_seen/k3/x", "split": "val_seen", "metrics": metrics, "budget": {}}
    file = tmp_path / "r.json"
    file.write_text(
        json.dumps({"rows": [_row("k3/x", 0.2) | {"budget": {"iterations": 1, "wall_s": 0}}, shuffled]})
    )
    table = R.write_table(file).read_text()
    assert "| k3/x | val_seen | 0.2 | 0.05 | -0.15 | 2.5 | 0 / 1 / 2 / 3 | 1.0 | 0.9 |" in table
    assert table.count("| k3/x |") == 2  # the trained row in the main table, the control in its own


def test_the_study_world_is_unchanged_and_a_larger_one_differs_only_in_houses() -> None:
    assert P.study_world(1, 10) is P.WORLD and P.study_world(1, None) is P.WORLD
    assert config_digest(P.study_world(3, 10)) == config_digest(P.study_world(3))
    assert config_digest(P.WORLD) == STUDY_DIGEST
    h20 = P.study_world(3, 20)
    assert (h20.houses, h20.goals_per_start, h20.paths_per_house) == (20, 3, 39)
    assert P.study_world(1, 20).to_dict() == {**P.WORLD.to_dict(), "houses": 20}
    # the roles are drawn anew from the count: the larger world's are not the study's
    assert assign_splits(h20) != assign_splits(P.WORLD)
    assert len(assign_splits(h20)["train"]) == 14
    with pytest.raises(ConfigError, match="houses"):
        P.study_world(3, 0)


def test_world_tags_and_run_folders(tmp_path: Path) -> None:
    assert [P.world_tag(k, n) for k, n in ((1, None), (1, 10), (3, 10), (1, 20), (3, 20))] == [
        "",
        "",
        "k3",
        "h20",
        "h20k3",
    ]
    assert P.world_prefix(3, 20) == "h20k3/" and P.world_prefix(1, 10) == ""
    study, h20 = P.Setup(tmp_path), P.Setup(tmp_path, goals_per_start=3, houses=20)
    runs = tmp_path / "runs"
    assert P.run_dir_of(study, "clean", "patch", 2) == runs / "clean-follower-seed2"
    assert P.run_dir_of(h20, "clean", "patch", 2) == runs / "h20k3-clean-follower-seed2"
    assert P.run_dir_of(P.Setup(tmp_path, houses=10), "clean", "patch", 0) == runs / "clean-follower"
    assert (study.cache_tag, h20.cache_tag) == ("", "-h20")
    # a row's encoder record is read where its encoder was saved (another house count: its own folder)
    assert study.encoder_file("patch-ipr") == tmp_path / "encoders" / "patch-ipr.safetensors"
    assert h20.encoder_file("patch-ipr") == tmp_path / "encoders-h20" / "patch-ipr.safetensors"
    assert h20.world_label() == "procedural (houses 20, seed 3, 39 paths/house, 3 goals per start)"


@pytest.fixture(scope="module")
def tiny_pair(tiny_study: Path) -> tuple[Path, P.Setup, WorldConfig]:
    """The 3-house study world and the same seed with 5 houses, in one study folder."""
    with tiny_study_world():
        big = P.Setup(tiny_study.parent, houses=5)
        assert big.world == tiny_study.parent / "world-h5"
        config = P.study_world(1, 5)
    return tiny_study, big, config


def test_a_larger_world_starts_with_the_study_houses(tiny_pair: tuple[Path, P.Setup, WorldConfig]) -> None:
    base, big, config = tiny_pair
    ours, theirs = P.scan_digests(big.world), P.scan_digests(base)
    assert len(ours) == 5 and len(theirs) == 3
    assert {s: ours[s] for s in theirs} == theirs  # house i depends on the seed and i alone
    assert len(set(ours.values())) == 5  # and the new houses are new
    assert P.house_digest_of(big.world) != P.house_digest_of(base)
    assert config.houses == 5


def test_a_larger_world_refuses_a_changed_shared_house(tiny_pair: tuple[Path, P.Setup, WorldConfig]) -> None:
    base, big, _ = tiny_pair
    house = sorted((base / "houses").glob("*.json"))[0]
    text = house.read_text()
    try:
        house.write_text(text + " ")
        with tiny_study_world(), pytest.raises(ConfigError, match="houses differ"):
            _ = P.Setup(base.parent, houses=5).world
    finally:
        house.write_text(text)
    with tiny_study_world():
        assert P.Setup(base.parent, houses=5).world == big.world


def test_larger_worlds_rows_go_to_their_own_file(experiment_script: Callable[[str], ModuleType]) -> None:
    script = experiment_script("backdoor_world")
    h20k3 = script.RESULTS.with_name("backdoor_world_h20k3.json")
    args = script.parse_args(["--goals-per-start", "3", "--houses", "20"])
    assert args.results == h20k3
    assert script.results_flag(args) == ""
    assert script.world_flag(args) == " --goals-per-start 3 --houses 20"
    assert script.parse_args(["--houses", "10"]).results == script.RESULTS
    assert script.parse_args(["--houses", "20"]).results == script.RESULTS.with_name(
        "backdoor_world_h20.json"
    )
    for wrong in (["--goals-per-start", "3"], ["--houses", "30", "--goals-per-start", "3"], []):
        with pytest.raises(SystemExit, match="another world"):
            script.parse_args([*wrong, "--results", str(h20k3)])
    with pytest.raises(SystemExit, match="another world"):
        script.parse_args(["--houses", "20", "--goals-per-start", "3", "--results", str(script.RESULTS)])


def test_clean_rows_without_attack_stores_name_it(experiment_script: Callable[[str], ModuleType]) -> None:
    script = experiment_script("backdoor_world")
    assert script.clean_att_flag(script.parse_args([])) == ""
    bare = script.parse_args(["--clean-att"])
    assert bare.clean_att == [] and script.clean_att_flag(bare) == " --clean-att"
    assert script.clean_att_flag(script.parse_args(["--clean-att", "sig"])) == " --clean-att sig"
