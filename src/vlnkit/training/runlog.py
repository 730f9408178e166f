"""A run's scalars: ``log.jsonl`` (one line per iteration), ``curve.json`` and TensorBoard events."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vlnkit.io import atomic_open, write_json


class RunLog:
    """Appends per-iteration scalars; on resume, forgets lines after the checkpoint's iteration."""

    def __init__(self, run_dir: Path, *, enabled: bool, tensorboard: bool, resume_from: int = 0,
                 curve: list[dict[str, Any]] | None = None) -> None:
        self.run_dir = run_dir
        self.enabled = enabled
        self.curve: list[dict[str, Any]] = list(curve or [])
        self._writer: Any = None
        if not enabled:
            return
        self._truncate(run_dir / "log.jsonl", resume_from)
        if resume_from:
            write_json(run_dir / "curve.json", self.curve, indent=1)
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(run_dir / "tensorboard"), purge_step=resume_from + 1)

    @staticmethod
    def _truncate(path: Path, last: int) -> None:
        """Keep only the lines of iterations <= last (all of them are rewritten atomically)."""
        if not path.exists():
            return
        kept = [line for line in path.read_text().splitlines()
                if line.strip() and json.loads(line).get("iteration", 0) <= last]
        with atomic_open(path) as handle:
            handle.write("".join(f"{line}\n" for line in kept))

    def scalars(self, iteration: int, values: dict[str, float]) -> None:
        """Record one iteration's scalars."""
        if not self.enabled:
            return
        with (self.run_dir / "log.jsonl").open("a") as handle:
            handle.write(json.dumps({"iteration": iteration, **values}) + "\n")
        if self._writer is not None:
            for key, value in values.items():
                self._writer.add_scalar(key, value, iteration)

    def evaluation(self, iteration: int, summary: dict[str, float]) -> None:
        """Add one point (SR, SPL, nDTW, ...) to the learning curve and write curve.json."""
        self.curve.append({"iteration": iteration, **summary})
        if not self.enabled:
            return
        write_json(self.run_dir / "curve.json", self.curve, indent=1)
        if self._writer is not None:
            for key in ("sr", "spl", "ndtw", "ne"):
                if key in summary:
                    self._writer.add_scalar(f"val/{key}", summary[key], iteration)

    def close(self) -> None:
        """Flush and close the TensorBoard writer."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
