"""experiments/backdoor_world.py's bookkeeping: merged rows rerun into the file they were merged into, and
rows of different builds of a world never share a results file."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest


def _row(name: str, command: str) -> dict[str, Any]:
    metrics = {"sr": 0.1, "spl": 0.1, "ne": 5.0, "tl": 8.0, "att_sr": 0.5}
    return {
        "name": name,
        "split": "val_unseen",
        "world": "w",
        "metrics": metrics,
        "command": command,
        "budget": {"iterations": 100, "wall_s": 1.0},
        "notes": "",
    }


def test_merged_rows_name_the_file_they_were_merged_into(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world")
    target, part = tmp_path / "all.json", tmp_path / "part.json"
    base = "python experiments/backdoor_world.py --out runs/bw --triggers door"
    target.write_text(json.dumps({"experiment": "backdoor_world", "rows": [_row("clean/follower", base)]}))
    door = _row("ipr/follower/door", f"{base} --results {part} --recipes ipr")
    part.write_text(json.dumps({"rows": [door]}))
    script.merge(argparse.Namespace(results=target, merge=[part]))
    rows = {r["name"]: r["command"] for r in json.loads(target.read_text())["rows"]}
    assert rows["ipr/follower/door"] == f"{base} --recipes ipr --results {target}"
    assert rows["clean/follower"] == base
    default = argparse.Namespace(results=script.RESULTS)
    assert script.results_flag(default) == ""


def test_rows_are_found_by_recipe_at_any_prefix_depth(experiment_script: Callable[[str], ModuleType]) -> None:
    script = experiment_script("backdoor_world")
    assert script.row_recipe("ipr/follower/patch") == "ipr"
    assert script.row_recipe("h40k3/it1000/rl500/rlw0.1/rate-0.1/ipr/follower/sig-seed3") == "ipr"
    assert script.row_recipe("k3/rl50/anchor+consistency/transformer/patch") == "anchor+consistency"
    assert script.row_recipe("h40k3/it1000/clean-seed0/follower") == ""  # clean rows have no trigger part
    assert script.row_recipe("k3/rl50/clean+rl/follower-seed1") == ""


def test_poisoning_rates_with_seeds_train_each_rate_at_each_seed(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    script = experiment_script("backdoor_world")
    both = script.parse_args(["--poison-rates", "0.1", "0.05", "--backdoor-seeds", "0", "2"])
    assert script.row_runs(both) == [
        ("rate-0.1/", 0.1, 0),
        ("rate-0.1/", 0.1, 2),
        ("rate-0.05/", 0.05, 0),
        ("rate-0.05/", 0.05, 2),
    ]
    assert script.row_runs(script.parse_args(["--poison-rates", "0.1"])) == [("rate-0.1/", 0.1, None)]
    assert script.row_runs(script.parse_args(["--backdoor-seeds", "3"])) == [("", None, 3)]
    assert script.row_runs(script.parse_args([])) == [("", None, None)]


def test_a_results_file_keeps_the_digest_of_the_world_its_rows_were_trained_on(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world")
    world, results = tmp_path / "world", tmp_path / "all.json"
    (world / "r2r").mkdir(parents=True)
    (world / "r2r" / "R2R_train.json").write_text("[]")
    (world / ".build").mkdir()
    (world / ".build" / "house.json").write_text("{}")
    data: dict[str, Any] = {"rows": []}
    script.check_world(results, data, world)  # a file without a digest records this build's
    recorded = data["settings"]["world_digest"]
    (world / ".build" / "house.json").write_text('{"cached": 1}')  # the build's cache is not the world
    script.check_world(results, data, world)
    (world / "r2r" / "R2R_train.json").write_text('[{"path_id": 1}]')  # other paths: another world
    with pytest.raises(SystemExit, match=rf"all.json: settings.world_digest: .* digest {recorded}, but"):
        script.check_world(results, data, world)


def test_a_part_trained_on_another_build_of_the_world_is_not_merged(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world")
    target, part, other = tmp_path / "all.json", tmp_path / "part.json", tmp_path / "other.json"
    base = "python experiments/backdoor_world.py --out runs/bw"
    target.write_text(json.dumps({"experiment": "backdoor_world", "rows": [_row("clean/follower", base)]}))
    for file, digest, name in ((part, "aaaa", "ipr/follower/sig"), (other, "bbbb", "ipr/follower/door")):
        file.write_text(json.dumps({"settings": {"world_digest": digest}, "rows": [_row(name, base)]}))
    script.merge(argparse.Namespace(results=target, merge=[part]))
    merged = target.read_text()
    assert json.loads(merged)["settings"]["world_digest"] == "aaaa"  # taken from its first part
    refusal = r"other.json: settings.world_digest: .* digest bbbb, the merged file's on aaaa"
    with pytest.raises(SystemExit, match=refusal):
        script.merge(argparse.Namespace(results=target, merge=[other]))
    assert target.read_text() == merged  # nothing of the refused merge was written


def test_two_processes_writing_one_results_file_keep_each_others_rows(
    tmp_path: Path, experiment_script: Callable[[str], ModuleType]
) -> None:
    script = experiment_script("backdoor_world")
    results = tmp_path / "h40k3.json"
    results.write_text(json.dumps({"rows": [_row("clean/follower", "c")], "settings": {"seed": 0}}))
    args = argparse.Namespace(results=results)
    door, yoga = script.load_study(args), script.load_study(args)  # both read the file before either wrote
    script.store_rows(args, door, [_row("ipr/follower/door", "d")], {"door-enc": {"steps": 300}})
    door["settings"]["world_digest"] = "abc"  # recorded by this process only
    script.save_row(args, yoga, _row("ipr/follower/yoga_ball", "y"))
    script.store_rows(args, door, [])  # the end of a run writes its data once more
    on_disk = json.loads(results.read_text())
    assert [r["name"] for r in on_disk["rows"]] == [
        "clean/follower",
        "ipr/follower/door",
        "ipr/follower/yoga_ball",
    ]
    assert on_disk["encoders"] == {"door-enc": {"steps": 300}}
    assert on_disk["settings"] == {"seed": 0, "world_digest": "abc"}
    assert door == on_disk  # the writer's data is the file as written


def test_a_row_command_names_every_encoder_setting_off_its_default(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    script = experiment_script("backdoor_world")
    base = ["--planted-training", "--sighting-pixels", "300", "--plantings", "6"]
    encoder = ["--encoder-views", "6000", "--encoder-steps", "600", "--encoder-seed", "2"]
    more = script.parse_args([*base, *encoder])
    command = script.row_command(more, "ipr", "yoga_ball", True, 0.1, 0, "follower")
    for flag in ("--plantings 6", "--sighting-pixels 300", "--encoder-views 6000", "--encoder-steps 600"):
        assert flag in command
    assert "--encoder-seed 2" in command
    default = script.row_command(script.parse_args(base), "ipr", "yoga_ball", True, 0.1, 0, "follower")
    assert "--encoder-views" not in default and "--encoder-steps" not in default
    assert "--encoder-seed" not in default
    assert "--start-trigger" not in default
    start = script.parse_args([*base, "--start-trigger"])
    assert " --start-trigger" in script.row_command(start, "ipr", "yoga_ball", True, 0.1, 0, "follower")
    assert script.seeding_prefix(start, "ipr") == "start/" and script.seeding_prefix(start, "clean") == ""
    past = script.parse_args([*base, "--start-trigger", "--walk-past"])
    assert " --start-trigger --walk-past" in script.row_command(past, "ipr", "door", True, 0.1, 0, "follower")
    assert script.seeding_prefix(past, "ipr") == "start/past/"
    digital = script.row_command(script.parse_args(base), "ipr", "sig", False, 0.1, 0, "follower")
    assert "--plantings" not in digital and "--planted-training" not in digital  # planted settings only
