"""Continuous metrics on hand-checked positions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vlnkit.evaluation.continuous import (
    continuous_score,
    dedup_positions,
    path_length,
    point_dtw,
    summarize_continuous,
)


def test_path_length_and_dedup() -> None:
    p = np.array([[0, 0, 0], [0, 0, 0], [3, 4, 0], [3, 4, 0]], dtype=float)
    assert path_length(p) == 5.0
    assert dedup_positions(p).tolist() == [[0, 0, 0], [3, 4, 0]]


def test_point_dtw_by_hand() -> None:
    ref = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    pred = np.array([[0, 0, 0], [2, 1, 0]], dtype=float)
    # best warp: p0-r0 (0), p0-r1 (1), p1-r2 (1) = 2; matching p1 to r1 instead costs sqrt 2 + 1
    assert point_dtw(pred, ref) == pytest.approx(2.0)
    assert point_dtw(pred, ref) < math.sqrt(2) + 1


def test_score_success_is_strict_and_spl() -> None:
    pos = np.array([[0, 0, 0], [0, 2, 0], [0, 4, 0]], dtype=float)
    ref = pos.copy()
    s = continuous_score("a", pos, np.array([6.0, 4.0, 3.0]), 6.0, ref)
    assert s.sr == 0.0 and s.osr == 0.0 and s.spl == 0.0  # 3.0 m is not < 3.0
    s = continuous_score("a", pos, np.array([6.0, 4.0, 2.0]), 6.0, ref, collisions=2)
    assert s.sr == 1.0 and s.spl == 1.0 and s.ndtw == 1.0 and s.sdtw == 1.0 and s.tl == 4.0
    assert s.steps == 2 and s.collisions == 2
    summary = summarize_continuous([s, s])
    assert summary["num_episodes"] == 2 and summary["sr"] == 1.0
