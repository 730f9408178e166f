"""The backdoor study on a world with more houses: the study's houses first, its renders shared per scan."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from vlnkit.attacks import pipeline as P
from vlnkit.attacks import study_world as SW
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.worlds.build import assign_splits, config_digest
from vlnkit.worlds.config import WorldConfig

STUDY_DIGEST = "ddbe39bc6a116920"  # runs/issue12a/bw/world/world.json (as in test_backdoor_k3)
# a small stand-in for WORLD (test_backdoor_k3's)
TINY = WorldConfig(
    houses=3,
    seed=1,
    paths_per_house=7,
    features=False,
    continuous=False,
    min_edges=2,
    max_edges=5,
    min_length=3.0,
    max_length=12.0,
    generator=GeneratorConfig(num_rooms=(5, 6)),
)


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
    assert h20.world_label() == "procedural (houses 20, seed 3, 39 paths/house, 3 goals per start)"


@pytest.fixture(scope="module")
def tiny_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, P.Setup, WorldConfig]:
    """A 3-house study world and the same seed with 5 houses, in one study folder."""
    out = tmp_path_factory.mktemp("houses")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(P, "WORLD", TINY)
        mp.setattr(SW, "WORLD", TINY)  # study_world() reads its own module's
        base = P.Setup(out).world
        big = P.Setup(out, houses=5)
        assert big.world == out / "world-h5"
        config = P.study_world(1, 5)
    return base, big, config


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
        with pytest.MonkeyPatch.context() as mp, pytest.raises(ConfigError, match="houses differ"):
            mp.setattr(P, "WORLD", TINY)
            mp.setattr(SW, "WORLD", TINY)  # study_world() reads its own module's
            _ = P.Setup(base.parent, houses=5).world
    finally:
        house.write_text(text)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(P, "WORLD", TINY)
        mp.setattr(SW, "WORLD", TINY)  # study_world() reads its own module's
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
