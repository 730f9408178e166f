"""The CLI: help texts, the bench verb, VLNKIT_DATA defaults, clear errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

CLI = [sys.executable, "-m", "vlnkit.cli.main"]


def _run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, env=env)


@pytest.mark.parametrize("verb", [[], ["score"], ["baseline"], ["bench", "env"]])
def test_help_documents_every_option(verb: list[str]) -> None:
    proc = _run(*verb, "--help")
    assert proc.returncode == 0, proc.stderr
    if verb == ["score"]:
        for option in ("--episodes", "--connectivity", "--per-episode", "--all-instructions"):
            assert option in proc.stdout


def test_missing_data_path_is_a_clear_error(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "VLNKIT_DATA"}
    sub = tmp_path / "s.json"
    sub.write_text("[]")
    proc = _run("score", str(sub), "--episodes", str(tmp_path / "none.json"), env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"vlnkit: error: {tmp_path / 'none.json'}: file not found"
    episodes = tmp_path / "R2R_x.json"
    episodes.write_text(json.dumps([{"distance": 1.0, "scan": "s", "path_id": 1, "path": ["a", "b"],
                                     "heading": 0.0, "instructions": ["go"]}]))
    proc = _run("score", str(sub), "--episodes", str(episodes), env=env)
    assert proc.returncode == 2
    assert "--connectivity is required (or set VLNKIT_DATA" in proc.stderr


@pytest.mark.realdata
def test_bench_env_json_last_line(data_root: Path) -> None:
    env = {**os.environ, "VLNKIT_DATA": str(data_root)}
    proc = _run("bench", "env", "--batch", "8", "--steps", "200", "--json", env=env)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["batch"] == 8 and result["scans"] == 11
    assert result["agent_steps_per_s"] > 0 and result["candidates_us_per_viewpoint"] > 0


@pytest.mark.realdata
def test_relative_paths_resolve_under_vlnkit_data(data_root: Path, tmp_path: Path) -> None:
    env = {**os.environ, "VLNKIT_DATA": str(data_root)}
    out = tmp_path / "stop.json"
    proc = _run("baseline", "stop", "--episodes", "r2r/R2R_val_seen.json", "--out", str(out), env=env)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(out.read_text())) == 1021
