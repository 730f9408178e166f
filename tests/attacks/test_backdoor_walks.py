"""The per-episode walk records of pipeline._walk: moves, revisits, and the scorer's success test."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from vlnkit.attacks.pipeline import _walk

# a line a - b - c - d, 1.5 m apart
DIST = np.abs(np.subtract.outer(np.arange(4), np.arange(4))) * 1.5
GRAPH = SimpleNamespace(idx="abcd".index, distances=DIST)


def test_a_walk_counts_moves_not_turns_and_revisits() -> None:
    ep = SimpleNamespace(instr_id="e", goal="d", path=["a", "d"])
    rec = _walk(GRAPH, ep, [["b", 0.0], ["b", 0.5], ["c", 0.5], ["b", 0.5], ["c", 1.0]], max_steps=10)
    assert rec["walk"] == ["b", "c", "b", "c"] and rec["moves"] == 3 and rec["revisits"] == 2
    assert rec["length"] == 4.5 and rec["final_dist"] == 1.5 and rec["first_near_move"] == 1
    assert rec["success"] and not rec["out_of_steps"]


def test_a_stop_exactly_at_the_success_distance_fails_as_in_the_scorer() -> None:
    ep = SimpleNamespace(instr_id="e", goal="d", path=["a", "d"])
    rec = _walk(GRAPH, ep, ["a", "b"], max_steps=10)  # b is 3.0 m from d
    assert rec["final_dist"] == 3.0 and not rec["success"] and rec["first_near_move"] == -1
