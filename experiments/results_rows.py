"""RESULTS.md's ``experiment`` / ``rows`` for the experiment files that keep detailed records.

``r2r_objects.py`` (its ``cells``), ``world_follower.py`` (its ``runs``) and ``r2r_speaker.py``
write detailed records of their own; :func:`with_rows` adds the shape every results file shares
(``experiment``, top-level ``command``, ``machine``, ``settings``, ``rows[]`` with name, split,
world, metrics, command, budget, notes), derived from those records, so the two never disagree.
Run as a script, it rewrites existing results files in place (the same numbers, nothing retrained):

    python experiments/results_rows.py experiments/results/r2r_objects.json ...
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

METRIC_KEYS = ("sr", "spl", "ne", "osr", "tl", "ndtw")  # as `vlnkit score` prints them


def _metrics(record: dict[str, Any]) -> dict[str, float]:
    return {k: record[k] for k in METRIC_KEYS if record.get(k) is not None}


def cell_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    """r2r_objects-style cells: one row per cell, scored on all of val_seen."""
    minutes = data["settings"]["cell_minutes"]
    return [{"name": c["cell"], "split": "val_seen", "world": "r2r", "metrics": _metrics(c),
             "command": c["command"],
             "budget": {"minutes": minutes, "iterations": c["iterations"], "wall_s": c.get("train_wall_s")},
             "notes": c.get("note", "") or c.get("status", "")}
            for c in data["cells"]]


def run_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    """world_follower-style runs (one per variant and seed) and the random agent, on val_unseen."""
    world = f"procedural (houses {data['world']['houses']}, seed {data['world']['seed']})"
    iterations = data["recipe"]["iterations"]
    rows = [{"name": "random", "split": "val_unseen", "world": world, "metrics": _metrics(data["random"]),
             "command": data["command"], "budget": {"iterations": 0}, "notes": "the random baseline"}]
    for r in data["runs"]:
        command = f"{data['command']} --variants {r['variant']} --seeds {r['seed']}"
        rows.append({"name": f"{r['variant']}-seed{r['seed']}", "split": "val_unseen", "world": world,
                     "metrics": _metrics(r["val_unseen"]), "command": command,
                     "budget": {"iterations": iterations, "wall_s": r["wall_s"]},
                     "notes": f"checkpoint picked on val_seen ({r['best_val_seen']['metric']}); "
                              f"{r['sr_points_over_random']:+.1f} SR points over random"})
    return rows


def speaker_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    """r2r_speaker: the follower with speaker-augmented data beside the grid's baseline cell."""
    base = data["baseline_cell"]
    iterations = data["follower_train_values"]["iterations"]
    return [
        {"name": "follower+speaker_aug", "split": "val_seen", "world": "r2r",
         "metrics": _metrics(data["with_augmentation"]), "command": data["command"],
         "budget": {"iterations": iterations, "wall_s": data["timings"]["follower_train_s"]},
         "notes": f"R2R train + {data['augmented_episodes']} speaker-augmented episodes"},
        {"name": base["cell"], "split": "val_seen", "world": "r2r", "metrics": _metrics(base),
         "command": "see experiments/results/r2r_objects.json (the grid's cell)",
         "budget": {"iterations": base["iterations"]}, "notes": "R2R train only (the grid's cell)"},
    ]


def shared_settings(data: dict[str, Any]) -> dict[str, Any]:
    """The settings every row of a detailed record shares (RESULTS.md's top-level ``settings``)."""
    if "cells" in data:
        return data["settings"]
    if "runs" in data:
        return {"world": data["world"], "recipe": data["recipe"]}
    return {"speaker_iterations": data["speaker"]["iterations"], "follower": data["follower_train_values"]}


LOAD_NOTE = "timings taken while other jobs shared the 2 cores"


def machine_record(*, full_platform: bool = False, threads: int = 1, **extra: str) -> dict[str, Any]:
    """RESULTS.md's ``machine`` entry of a CPU run: python, torch (and the OS with ``full_platform``),
    threads, device and the CPU's model, then ``extra`` (a load note, an LLM server). The CPU is named
    because trained weights differ across CPU types (floating-point kernels), though not the code."""
    import platform

    import torch

    os_entry = {"platform": platform.platform()} if full_platform else {}
    return {"python": platform.python_version(), "torch": torch.__version__, **os_entry,
            "threads": threads, "device": "cpu", "cpu": cpu_model(), **extra}


def cpu_model() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``; else ``platform.processor()``, or "unknown")."""
    import platform

    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def load_results(path: Path, experiment: str, settings: dict[str, Any], **machine: str) -> dict[str, Any]:
    """The results file at ``path`` if it exists (rows are added to it), else a new one in RESULTS.md's
    shape with no rows: ``experiment``, an empty ``command``, ``machine_record(**machine)``, ``settings``."""
    from vlnkit.io import read_json

    if path.exists():
        return read_json(path)
    return {"experiment": experiment, "command": "", "machine": machine_record(**machine),
            "settings": settings, "rows": []}


# files written before the scripts recorded their machine keep this instead of a guess
MACHINE_NOT_RECORDED = {"note": "not recorded by this run (written before its script recorded the machine)"}


def with_rows(experiment: str, data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with ``experiment`` first, ``rows`` derived from its detailed records, and its
    ``machine`` and ``settings`` (kept when the record has them)."""
    if "cells" in data:
        rows = cell_rows(data)
    elif "runs" in data:
        rows = run_rows(data)
    else:
        rows = speaker_rows(data)
    head = {"experiment": experiment, "command": data["command"],
            "machine": data.get("machine", MACHINE_NOT_RECORDED),
            "settings": data.get("settings", shared_settings(data))}
    return {**head, **{k: v for k, v in data.items() if k not in (*head, "rows")}, "rows": rows}


def main() -> None:
    """Rewrite the named results files with their rows (atomically)."""
    from vlnkit.io import write_json

    for name in sys.argv[1:]:
        path = Path(name)
        write_json(path, with_rows(path.stem, json.loads(path.read_text())), indent=1)
        print(f"rewrote {path}")


if __name__ == "__main__":
    main()
