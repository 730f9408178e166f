"""Every committed results file has RESULTS.md's shape (../shared/RESULTS.md)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results"
TOP = ("experiment", "command", "machine", "settings", "rows")
ROW = ("name", "split", "world", "metrics", "command", "budget")


@pytest.mark.parametrize("path", sorted(RESULTS.glob("*.json")), ids=lambda p: p.name)
def test_results_file_has_the_shared_shape(path: Path) -> None:
    data = json.loads(path.read_text())
    assert [k for k in TOP if k not in data] == [], path.name
    assert data["rows"], path.name
    for row in data["rows"]:
        assert [k for k in ROW if k not in row] == [], (path.name, row.get("name"))
        assert isinstance(row["metrics"], dict), (path.name, row["name"])


def test_with_rows_adds_machine_and_settings_it_was_not_given(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    module = experiment_script("results_rows")
    record = {
        "command": "python experiments/world_follower.py",
        "world": {"houses": 2, "seed": 0},
        "recipe": {"iterations": 5},
        "random": {"sr": 0.1},
        "runs": [],
    }
    out = module.with_rows("world_follower", record)
    assert list(out)[:4] == ["experiment", "command", "machine", "settings"]
    assert out["settings"] == {"world": record["world"], "recipe": record["recipe"]}
    assert out["machine"] == module.MACHINE_NOT_RECORDED
    given = module.with_rows("world_follower", {**record, "machine": {"threads": 1}})
    assert given["machine"] == {"threads": 1}


def test_machine_record_names_the_interpreter_torch_and_the_cpu_then_the_extras(
    experiment_script: Callable[[str], ModuleType],
) -> None:
    import platform

    import torch

    module = experiment_script("results_rows")
    record = module.machine_record(full_platform=True, note=module.LOAD_NOTE)
    assert record == {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "platform": platform.platform(),
        "threads": 1,
        "device": "cpu",
        "cpu": module.cpu_model(),
        "note": module.LOAD_NOTE,
    }
    assert record["cpu"] and record["cpu"] != "unknown"  # this Linux machine names its CPU
    assert "platform" not in module.machine_record(llm_server="xllamacpp")
    assert module.machine_record(threads=2)["threads"] == 2


def test_load_results_starts_a_file_in_the_shared_shape_or_reads_the_one_there(
    experiment_script: Callable[[str], ModuleType], tmp_path: Path
) -> None:
    module = experiment_script("results_rows")
    path = tmp_path / "x.json"
    new = module.load_results(path, "x", {"seed": 0}, note="n")
    assert list(new) == list(TOP) and new["rows"] == [] and new["machine"]["note"] == "n"
    path.write_text(json.dumps({**new, "rows": [{"name": "a"}]}))
    assert module.load_results(path, "other", {})["rows"] == [{"name": "a"}]
