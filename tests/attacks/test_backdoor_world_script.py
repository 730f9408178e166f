"""experiments/backdoor_world.py's bookkeeping: merged rows rerun into the file they were merged into."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any


def _row(name: str, command: str) -> dict[str, Any]:
    metrics = {"sr": 0.1, "spl": 0.1, "ne": 5.0, "tl": 8.0, "att_sr": 0.5}
    return {"name": name, "split": "val_unseen", "world": "w", "metrics": metrics, "command": command,
            "budget": {"iterations": 100, "wall_s": 1.0}, "notes": ""}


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
