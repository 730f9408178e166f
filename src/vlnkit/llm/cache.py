"""Answers keyed by (model, messages, parameters), kept in one append-only JSONL file for exact replay.

Each line is one finished request: ``{"key", "model", "text", "prompt_tokens",
"completion_tokens", "latency_s", "finish_reason", "error"}``. Lines are appended and flushed
one at a time under a lock, so a crash loses at most the line being written; a torn last line
is skipped on reading (and named in ``skipped``). A failed request (``error`` set) is recorded
too: a replay then takes the same failure path, while a live run asks the server again.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vlnkit.errors import DataFormatError

CACHE_FILE = "llm_cache.jsonl"
_FIELDS = ("text", "prompt_tokens", "completion_tokens", "latency_s", "finish_reason", "error")


def request_key(model: str, messages: Sequence[Mapping[str, str]], params: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a request: what decides the answer, nothing else."""
    canon = json.dumps(
        {"model": model, "messages": list(messages), "params": dict(params)},
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=False,
    )
    return hashlib.sha256(canon.encode()).hexdigest()


class ResponseCache:
    """A JSONL file of answers by request key; ``path`` a file, or a folder holding ``llm_cache.jsonl``."""

    def __init__(self, path: str | Path, *, read_only: bool = False) -> None:
        path = Path(path)
        self.path = path / CACHE_FILE if path.is_dir() or not path.suffix else path
        self.read_only = read_only
        self.skipped: list[int] = []  # line numbers that were torn or not cache records
        self._lock = threading.Lock()
        self._entries: dict[str, dict[str, Any]] = {}
        if self.path.is_file():
            self._load()
        elif read_only:
            raise DataFormatError("no response cache here (expected a file written by a run)", path=self.path)

    def _load(self) -> None:
        with open(self.path, encoding="utf-8") as handle:
            for number, line in enumerate(handle, start=1):
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    self.skipped.append(number)
                    continue
                if not isinstance(record, dict) or not isinstance(record.get("key"), str):
                    self.skipped.append(number)
                    continue
                self._entries[record["key"]] = record

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: object) -> bool:
        return key in self._entries

    def get(self, key: str) -> dict[str, Any] | None:
        """The stored record of a request key, or None."""
        return self._entries.get(key)

    def put(self, key: str, model: str, record: Mapping[str, Any]) -> None:
        """Store one answer (in memory and as one flushed line; a read-only cache keeps it in memory)."""
        entry = {"key": key, "model": model, **{k: record.get(k) for k in _FIELDS}}
        with self._lock:
            self._entries[key] = entry
            if self.read_only:
                return
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a", encoding="utf-8") as handle:
                handle.write(json.dumps(entry, ensure_ascii=False) + "\n")
                handle.flush()
                os.fsync(handle.fileno())
