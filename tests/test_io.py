"""vlnkit.io: the exclusive lock that lets processes take turns rewriting one file."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from vlnkit.io import exclusive_lock, read_json, write_json


def test_a_second_holder_waits_until_the_first_releases(tmp_path: Path) -> None:
    pytest.importorskip("fcntl")  # POSIX only; elsewhere the lock is documented as absent
    target = tmp_path / "results.json"
    write_json(target, {"rows": []})
    order: list[str] = []

    def add(name: str, hold_s: float) -> None:
        with exclusive_lock(target):
            data = read_json(target)
            order.append(f"{name} in")
            time.sleep(hold_s)  # a slow read-modify-write: the other must not read in between
            data["rows"].append(name)
            write_json(target, data)
            order.append(f"{name} out")

    first = threading.Thread(target=add, args=("a", 0.3))
    first.start()
    time.sleep(0.05)
    add("b", 0.0)
    first.join()
    assert order == ["a in", "a out", "b in", "b out"]
    assert read_json(target)["rows"] == ["a", "b"]  # without the lock "b" reads before "a" writes
    assert (tmp_path / "results.json.lock").is_file()
