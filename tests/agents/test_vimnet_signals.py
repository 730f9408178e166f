"""VIM-Net self-tuning's step-back signals: their scores on hand-made moves and the quality measures."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vlnkit.agents.vimnet import VimNetConfig
from vlnkit.agents.vimnet.signals import auc, move_scores, signal_quality
from vlnkit.errors import ConfigError


def test_margin_compares_each_move_with_the_best_other_valid_move() -> None:
    vals = torch.tensor([[0.9, 0.5, 0.2, 0.99], [0.3, 0.0, 0.0, 0.0]])  # (B=2, K=4)
    mask = torch.tensor([[True, True, True, False], [True, False, False, False]])
    logits = torch.tensor([[2.0, 1.0, 0.0, float("-inf"), 0.5], [1.0, *[float("-inf")] * 3, 1.0]])
    s = move_scores(vals, logits, mask)
    # agent 0: the best valid move (0.9) against 0.5; the others against 0.9; the invalid 0.99 ignored
    assert s["margin"][0, :3].tolist() == pytest.approx([(1 + 0.4) / 2, (1 - 0.4) / 2, (1 - 0.7) / 2])
    assert s["margin"][1, 0].item() == 1.0  # no other move: never suspect
    assert s["val"] is vals
    assert s["prob"][1, 0].item() == pytest.approx(0.5)  # against STOP
    assert s["prob"][0, :3].sum().item() < 1.0 and s["prob"][0, 3].item() == 0.0


def test_auc_counts_how_often_an_off_path_move_scores_lower() -> None:
    off = np.array([True, True, False, False])
    assert auc(np.array([0.1, 0.2, 0.8, 0.9]), off) == 1.0
    assert auc(np.array([0.9, 0.8, 0.2, 0.1]), off) == 0.0
    assert auc(np.full(4, 0.5), off) == 0.5
    assert np.isnan(auc(np.ones(3), np.zeros(3, dtype=bool)))


def test_signal_quality_reports_precision_and_recall_of_low_scores() -> None:
    scores = np.array([0.1, 0.2, 0.3, 0.6, 0.9])
    off = np.array([True, False, True, False, False])
    q = signal_quality(scores, off, [0.25, 0.5, 0.05])
    assert q["moves"] == 5 and q["off_path_rate"] == 0.4
    assert q["thresholds"]["0.25"] == {"flagged": 0.4, "precision": 0.5, "recall": 0.5}
    assert q["thresholds"]["0.5"] == {"flagged": 0.6, "precision": round(2 / 3, 4), "recall": 1.0}
    assert q["thresholds"]["0.05"]["precision"] is None  # nothing flagged
    with pytest.raises(ConfigError, match="signal_quality"):
        signal_quality(scores, off[:3], [0.5])


def test_an_unknown_signal_is_refused() -> None:
    with pytest.raises(ConfigError, match="backtrack_signal"):
        VimNetConfig(backtrack_signal="entropy")
