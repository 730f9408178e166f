"""Bad input on the command line (issue 16): one line naming the file or option, exit 2, no traceback.

Every case runs ``vlnkit.cli.main.app`` through typer's CliRunner. A project error (VlnkitError)
exits 2 with ``vlnkit: error: ...`` on stderr; Ctrl-C on a resumable verb exits 130.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from vlnkit.agents import registry
from vlnkit.cli.main import app
from vlnkit.datasets.r2r import write_r2r
from vlnkit.scenes import Scenes
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.serialize import write_house
from vlnkit.training.testing import TinyConfig, TinyPolicy, grid_episodes, grid_scenes

runner = CliRunner()
READ_ONLY = Path("/sys")  # creating a file there fails even for root (chmod does not stop root)


def vlnkit(*args: object) -> Result:
    """Run ``vlnkit ARGS`` in-process."""
    return runner.invoke(app, [str(a) for a in args])


def refused(result: Result, *needles: str, code: int = 2) -> str:
    """Assert a clean refusal: the exit code, one stderr line holding every needle, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(autouse=True)
def tiny_agent(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tiny test agent is trainable as ``vlnkit train tiny``."""
    monkeypatch.setitem(registry.AGENTS, TinyConfig.name, registry.AgentSpec.of(TinyPolicy, TinyConfig))


@pytest.fixture
def grid(tmp_path: Path) -> Scenes:
    """The 3 x 3 grid scan in a fresh connectivity folder."""
    return grid_scenes(tmp_path / "connectivity")


@pytest.fixture
def r2r_file(tmp_path: Path) -> Path:
    """An R2R file of 12 valid grid episodes."""
    path = tmp_path / "R2R_grid.json"
    write_r2r(path, grid_episodes(count=12))
    return path


# ----------------------------------------------------------------- 1. output paths

FILE_VERBS = {  # verb -> (arguments before --out / the output option, the option)
    "baseline": (["baseline", "stop", "--episodes", "none.json"], "--out"),
    "score": (["score", "none.json", "--episodes", "none.json"], "--per-episode"),
    "eval": (["eval", "none", "--episodes", "none.json"], "--out"),
    "speaker augment": (["speaker", "augment", "none", "--scans-from", "none.json", "--paths", "4"], "--out"),
    "world render": (["world", "render", "none", "--scan", "s", "--viewpoint", "v"], "--out"),
    "world map": (["world", "map", "none", "--scan", "s"], "--out"),
}
DIR_VERBS = {
    "train": ["train", "tiny", "--episodes", "none.json"],
    "speaker train": ["speaker", "train", "--episodes", "none.json"],
    "world build": ["world", "build", "--houses", "1"],
    "demo": ["demo", "--houses", "1"],
    "regions": ["regions", "none.house"],
}


@pytest.mark.parametrize("verb", sorted(FILE_VERBS))
def test_output_file_paths_are_checked_before_work(verb: str, tmp_path: Path) -> None:
    args, option = FILE_VERBS[verb]
    folder = tmp_path / "a_folder"
    folder.mkdir()
    (folder / "kept.txt").write_text("mine")
    plain = tmp_path / "plain.txt"
    plain.write_text("mine too")
    refused(vlnkit(*args, option, folder), option, str(folder), "is a folder")
    refused(vlnkit(*args, option, plain / "sub" / "x.json"), option, str(plain), "is a file, not a folder")
    refused(vlnkit(*args, option, READ_ONLY / "x.json"), option, "cannot write into /sys")
    assert (folder / "kept.txt").read_text() == "mine" and plain.read_text() == "mine too"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder", "plain.txt"]


@pytest.mark.parametrize("verb", sorted(DIR_VERBS))
def test_output_folders_are_checked_before_work(verb: str, tmp_path: Path) -> None:
    plain = tmp_path / "plain.txt"
    plain.write_text("mine")
    refused(vlnkit(*DIR_VERBS[verb], "--out", plain), "--out", str(plain), "is a file; expected a folder")
    refused(vlnkit(*DIR_VERBS[verb], "--out", plain / "run"), "--out", "is a file, not a folder")
    refused(vlnkit(*DIR_VERBS[verb], "--out", READ_ONLY / "run"), "--out", "cannot write into /sys")
    assert plain.read_text() == "mine" and [p.name for p in tmp_path.iterdir()] == ["plain.txt"]


# ----------------------------------------------------------------- 2. numbers out of range

OUT_OF_RANGE = [
    (["baseline", "random", "--episodes", "e.json", "--out", "o.json", "--seed", "-1"],
     "--seed: expected an integer in [0, 4,294,967,295], got -1"),
    (["bench", "env", "--seed", "-5"], "--seed: expected an integer in [0,"),
    (["world", "build", "--out", "w", "--houses", str(10**12)],
     "--houses: expected an integer in [1, 10,000], got 1000000000000"),
    (["world", "build", "--out", "w", "--paths-per-house", str(10**9)], "--paths-per-house: expected"),
    (["world", "build", "--out", "w", "--seed", "-1"], "--seed: expected an integer in [0,"),
    (["train", "tiny", "--episodes", "e.json", "--out", "r", "--batch-size", str(10**5)],
     "--batch-size: expected an integer in [1, 4,096], got 100000"),
    (["train", "tiny", "--episodes", "e.json", "--out", "r", "--iterations", str(10**9)],
     "--iterations: expected an integer in [1, 10,000,000]"),
    (["train", "tiny", "--episodes", "e.json", "--out", "r", "--seed", "-1"], "--seed: expected"),
    (["train", "tiny", "--episodes", "e.json", "--out", "r", "--max-steps", str(10**7)], "--max-steps"),
    (["speaker", "train", "--episodes", "e.json", "--out", "r", "--batch-size", str(10**6)],
     "--batch-size: expected an integer in [1, 4,096]"),
    (["bench", "env", "--batch", str(10**9)], "--batch: expected an integer in [1, 4,096], got 1000000000"),
    (["bench", "env", "--steps", str(10**12)], "--steps: expected an integer in [1, 100,000,000]"),
    (["demo", "--out", "d", "--iterations", str(10**9)], "--iterations: expected an integer in [1,"),
    (["demo", "--out", "d", "--houses", str(10**9)], "--houses: expected an integer in [1, 10,000]"),
    (["speaker", "augment", "ck", "--scans-from", "e.json", "--paths", str(10**9), "--out", "a.json"],
     "--paths: expected an integer in [1, 1,000,000]"),
    (["speaker", "augment", "ck", "--scans-from", "e.json", "--paths", "3", "--out", "a.json", "--seed",
      "-1"], "--seed: expected"),
    (["eval", "ck", "--episodes", "e.json", "--out", "s.json", "--batch-size", str(10**6)], "--batch-size"),
    *[(["score", "s.json", "--episodes", "e.json", "--success-distance", value],
       f"--success-distance: expected a finite distance > 0 metres, got {float(value)}")
      for value in ("inf", "nan", "0", "-3")],
    (["eval", "ck", "--episodes", "e.json", "--out", "s.json", "--device", "gpu0"],
     "--device: unknown device 'gpu0'; expected auto, cpu, cuda, cuda:N (N a GPU index) or mps"),
    (["train", "tiny", "--episodes", "e.json", "--out", "r", "--device", "gpu0"],
     "--device: unknown device 'gpu0'"),
    (["speaker", "train", "--episodes", "e.json", "--out", "r", "--device", "cuda0"],
     "--device: unknown device 'cuda0'"),
]


@pytest.mark.parametrize(("args", "message"), OUT_OF_RANGE, ids=[" ".join(a[:2]) + " " + a[-2]
                                                                 for a, _ in OUT_OF_RANGE])
def test_numbers_out_of_range_are_refused(args: list[str], message: str, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    refused(vlnkit(*args), message)
    assert list(tmp_path.iterdir()) == []  # refused before anything was written


def test_a_known_device_form_without_the_hardware_is_not_called_unknown() -> None:
    import torch

    from vlnkit.errors import ConfigError
    from vlnkit.training.distributed import pick_device

    assert pick_device("cpu").type == "cpu"
    with pytest.raises(ConfigError, match="unknown device 'gpu0'"):
        pick_device("gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match=r"--device cuda:1: no GPU is visible"):
            pick_device("cuda:1")


# ----------------------------------------------------------------- 3. messages that name the file


def test_an_empty_episode_file_says_so(grid: Scenes, tmp_path: Path) -> None:
    empty = tmp_path / "R2R_empty.json"
    empty.write_text("[]")
    conn = ["--connectivity", grid.directory]
    refused(vlnkit("baseline", "stop", "--episodes", empty, "--out", tmp_path / "s.json", *conn),
            f"{empty}: holds no episodes")
    refused(vlnkit("train", "tiny", "--episodes", empty, "--out", tmp_path / "run", *conn),
            f"{empty}: holds no episodes")
    refused(vlnkit("speaker", "train", "--episodes", empty, "--out", tmp_path / "sp", *conn),
            f"{empty}: holds no episodes")
    assert not (tmp_path / "run").exists() and not (tmp_path / "s.json").exists()
    (tmp_path / "s.json").write_text("[]")
    refused(vlnkit("score", tmp_path / "s.json", "--episodes", empty, *conn), f"{empty}: holds no episodes")


def test_a_relative_vlnkit_data_that_points_nowhere_says_where_it_looked(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, r2r_file: Path, grid: Scenes) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VLNKIT_DATA", "nowhere/data")
    line = refused(vlnkit("baseline", "stop", "--episodes", "r2r/R2R_val_seen.json", "--out", "s.json",
                          "--connectivity", grid.directory), "--episodes: not found")
    assert f"{tmp_path}/r2r/R2R_val_seen.json" in line
    assert f"VLNKIT_DATA=nowhere/data (resolved to {tmp_path}/nowhere/data)" in line
    assert f"{tmp_path}/nowhere/data/r2r/R2R_val_seen.json" in line
    refused(vlnkit("baseline", "stop", "--episodes", r2r_file, "--out", "s.json"),
            f"--connectivity not given, and VLNKIT_DATA=nowhere/data (resolved to {tmp_path}/nowhere/data) "
            "is not a folder")


@pytest.mark.parametrize(("change", "message"), [
    ({"path": ["v4", "nope", "v3"]}, "record 0_0: field 'path[1]': viewpoint 'nope' is not in scan 'grid'"),
    ({"path": ["v0", "v8"]}, "record 0_0: field 'path[1]': the reference path jumps from v0 to v8"),
    ({"scan": "elsewhere"}, "record 0_0: field 'scan': scan 'elsewhere' is not a loaded scan"),
])
def test_bad_reference_paths_name_the_episode_file(change: dict[str, object], message: str, grid: Scenes,
                                                   r2r_file: Path, tmp_path: Path) -> None:
    records = json.loads(r2r_file.read_text())
    records[0].update(change)  # path_id 0: its first instruction is instr_id 0_0
    bad = tmp_path / "R2R_bad.json"
    bad.write_text(json.dumps(records))
    conn = ["--connectivity", grid.directory]
    refused(vlnkit("baseline", "shortest", "--episodes", bad, "--out", tmp_path / "s.json", *conn),
            f"{bad}: {message}")
    refused(vlnkit("train", "tiny", "--episodes", r2r_file, "--episodes", bad, "--out", tmp_path / "run",
                   *conn), f"{bad}: {message}")
    refused(vlnkit("train", "tiny", "--episodes", r2r_file, "--val-episodes", bad, "--out", tmp_path / "run",
                   "--eval-every", "1", *conn), f"{bad}: {message}")
    assert not (tmp_path / "s.json").exists() and not (tmp_path / "run").exists()


# ----------------------------------------------------------------- 4. world map


@pytest.fixture
def world(tmp_path: Path) -> Path:
    """A world folder holding one generated one-storey house (no datasets, no features)."""
    house = generate_house(0)
    write_house(tmp_path / "world" / "houses" / f"{house.scan}.json", house)
    return tmp_path / "world"


def _house_scan(world: Path) -> str:
    return next((world / "houses").glob("*.json")).stem


def test_world_map_refuses_what_it_used_to_drop_or_ignore(world: Path, tmp_path: Path) -> None:
    from vlnkit.scenes.procedural.serialize import read_house

    scan = _house_scan(world)
    house = read_house(world / "houses" / f"{scan}.json")
    vps = [v.viewpoint_id for v in house.viewpoints]
    sub = tmp_path / "sub.json"
    sub.write_text(json.dumps([{"instr_id": "7_0", "trajectory": [[vps[0], 0.0, 0.0], ["ghost", 0.0, 0.0]]}]))
    png = tmp_path / "plan.png"
    base = ["world", "map", world, "--scan", scan, "--out", png]
    refused(vlnkit(*base, "--trajectory", sub, "--instr-id", "7_0"),
            f"{sub}: record 7_0: field 'trajectory': viewpoint 'ghost' (step 1) is not in house {scan!r}")
    refused(vlnkit(*base, "--instr-id", "7_0"), "--instr-id needs --trajectory")
    refused(vlnkit(*base, "--trajectory", sub), "--trajectory needs --instr-id")
    refused(vlnkit(*base, "--storey", str(house.storeys)),
            f"--storey {house.storeys}: house {scan!r} has storeys 0 to {house.storeys - 1}")
    refused(vlnkit(*base, "--storey", "-1"), "--storey -1")
    assert not png.exists()
    result = vlnkit(*base)  # the same house, storey 0, no trajectory: a picture
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------- 6. Ctrl-C on resumable verbs


def _interrupt(*args: object, **kwargs: object) -> None:
    raise KeyboardInterrupt


@pytest.mark.parametrize(("target", "args"), [
    ("vlnkit.training.runs.run_train", ["train", "tiny", "--episodes", "e.json"]),
    ("vlnkit.training.runs.run_speaker_train", ["speaker", "train", "--episodes", "e.json"]),
    ("vlnkit.worlds.build.build_world", ["world", "build", "--houses", "2"]),
])
def test_ctrl_c_on_a_resumable_verb_says_rerunning_resumes(target: str, args: list[str], tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(target, _interrupt)
    out = tmp_path / "out"
    refused(vlnkit(*args, "--out", out), "interrupted; run the same command again to resume",
            str(out), code=130)


def test_world_build_takes_goals_per_start_and_refuses_a_bad_multiple(tmp_path: Path) -> None:
    out = tmp_path / "w"
    refused(vlnkit("world", "build", "--houses", "1", "--paths-per-house", "4", "--goals-per-start", "3",
                   "--out", out), "paths_per_house", "multiple of goals_per_start (3)")
    zero = vlnkit("world", "build", "--houses", "1", "--goals-per-start", "0", "--out", out)
    refused(zero, "goals_per_start")
    assert not out.exists()  # nothing written before the config is valid
    built = vlnkit("world", "build", "--houses", "2", "--paths-per-house", "4", "--goals-per-start", "2",
                   "--no-features", "--out", out)
    assert built.exit_code == 0, built.output
    assert json.loads((out / "world.json").read_text())["config"]["goals_per_start"] == 2
