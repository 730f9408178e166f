"""One JSONL line per LLM decision (tokens, latency, path taken, errors) and per-episode summaries."""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vlnkit.llm.structured import PATHS, StructuredAnswer

LEDGER_FILE = "ledger.jsonl"


def decision_record(
    episode: str, step: int, kind: str, answer: StructuredAnswer, **extra: Any
) -> dict[str, Any]:
    """The ledger line of one decision: which episode and step, what was asked, how it was answered."""
    return {
        "episode": episode,
        "step": step,
        "kind": kind,
        "path": answer.path,
        "attempts": answer.attempts,
        "prompt_tokens": answer.prompt_tokens,
        "completion_tokens": answer.completion_tokens,
        "latency_s": round(answer.latency_s, 4),
        "cached": answer.cached,
        "errors": list(answer.errors),
        **extra,
    }


class Ledger:
    """Appends decision lines to ``path`` (flushed one by one, thread-safe) and keeps them in memory."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = None if path is None else Path(path)
        self.records: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text("")  # one run, one ledger

    def add(self, record: Mapping[str, Any]) -> None:
        """Record one decision."""
        line = dict(record)
        with self._lock:
            self.records.append(line)
            if self.path is not None:
                with open(self.path, "a", encoding="utf-8") as handle:
                    handle.write(json.dumps(line) + "\n")
                    handle.flush()
                    os.fsync(handle.fileno())


def summarize(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Decisions, tokens per decision, latency p50/p95 (live calls only), and the count of each path."""
    rows = list(records)
    live = [r["latency_s"] for r in rows if r.get("cached", 0) < r.get("attempts", 1)]
    lat = np.asarray(live, dtype=np.float64)
    n = max(1, len(rows))
    return {
        "decisions": len(rows),
        "prompt_tokens_per_decision": sum(r["prompt_tokens"] for r in rows) / n,
        "completion_tokens_per_decision": sum(r["completion_tokens"] for r in rows) / n,
        "latency_p50_s": float(np.percentile(lat, 50)) if len(lat) else 0.0,
        "latency_p95_s": float(np.percentile(lat, 95)) if len(lat) else 0.0,
        "paths": {p: sum(r["path"] == p for r in rows) for p in PATHS},
        "errors": sum(len(r.get("errors", ())) for r in rows),
    }


def per_episode(records: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """:func:`summarize` for each episode, plus the failures it met (error names, in order)."""
    grouped: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        grouped.setdefault(str(r["episode"]), []).append(r)
    return {
        ep: {**summarize(rows), "failures": [e for r in rows for e in r.get("errors", ())]}
        for ep, rows in grouped.items()
    }
