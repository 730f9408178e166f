"""The losses on hand-made tensors whose values are worked out by hand."""

from __future__ import annotations

import math

import pytest
import torch

from vlnkit.training import losses

INF = float("-inf")


def test_masked_cross_entropy_skips_finished_steps_and_weights() -> None:
    logits = torch.tensor([[[0.0, 0.0, INF]], [[5.0, INF, INF]]])  # (T=2, B=1, A=3)
    targets = torch.tensor([[1], [0]])
    mask = torch.tensor([[True], [False]])
    assert losses.masked_cross_entropy(logits, targets, mask).item() == pytest.approx(math.log(2))
    weights = torch.tensor([[3.0], [1.0]])
    weighted = losses.masked_cross_entropy(logits, targets, mask, weights)
    assert weighted.item() == pytest.approx(3 * math.log(2))


def test_progress_targets_normalized_and_clipped() -> None:
    distance = torch.tensor([[10.0, 0.0], [5.0, 0.0], [12.0, 0.0], [0.0, 0.0]])  # (T=4, B=2)
    target = losses.progress_targets(distance, distance[0])
    assert target[:, 0].tolist() == pytest.approx([0.0, 0.5, 0.0, 1.0])  # 1 - 12/10 clips to 0
    assert target[:, 1].tolist() == [1.0, 1.0, 1.0, 1.0]  # start at the goal
    pred = torch.tensor([[0.5, 1.0], [0.5, 1.0], [0.0, 1.0], [0.0, 1.0]])
    mask = torch.tensor([[True, True], [True, False], [True, False], [True, False]])
    assert losses.progress_loss(pred, target, mask).item() == pytest.approx(0.25 + 0 + 0 + 1.0)


def test_inflection_weights_from_known_sequences() -> None:
    # VLN-CE: coef = total steps / inflection steps; the first step is an inflection.
    seqs = [[1, 1, 1, 2, 0], [3, 3, 0]]  # inflections at t = 0, 3, 4 and t = 0, 2
    assert losses.inflection_counts(seqs[0]) == (5, 3)
    assert losses.inflection_coefficient(seqs) == pytest.approx(8 / 5)
    assert losses.inflection_coefficient([]) == 1.0
    targets = torch.tensor([[1, 3], [1, 3], [1, 0], [2, 0], [0, 0]])  # (T=5, B=2), column b = seqs[b] padded
    mask = torch.tensor([[True, True], [True, True], [True, True], [True, False], [True, False]])
    w = losses.inflection_weights(targets, mask, 1.6)
    assert w[:, 0].tolist() == pytest.approx([1.6, 1.0, 1.0, 1.6, 1.6])
    assert w[:, 1].tolist() == pytest.approx([1.6, 1.0, 1.6, 0.0, 0.0])


def test_future_targets_read_later_teacher_actions() -> None:
    targets = torch.tensor([[4], [5], [6]])  # (T=3, B=1)
    mask = torch.tensor([[True], [True], [True]])
    fut = losses.future_targets(targets, mask, 2)  # (3, 1, 2)
    ig = losses.IGNORE
    assert fut[:, 0].tolist() == [[5, 6], [6, ig], [ig, ig]]
    logits = torch.zeros(3, 1, 2, 7)
    assert losses.future_action_loss(logits, fut).item() == pytest.approx(3 * math.log(7))
    logits[0, 0, 1, 6] = INF  # a target the head deems invalid is skipped, not an infinite loss
    assert losses.future_action_loss(logits, fut).item() == pytest.approx(2 * math.log(7))


def test_stop_bonus_and_discounted_returns() -> None:
    rewards = torch.tensor([[1.0, 2.0], [0.5, 1.0], [0.0, 0.0]])  # (T=3, B=2)
    stopped = torch.tensor([[False, False], [True, False], [False, False]])
    final = torch.tensor([[4.0, 3.0], [2.0, 2.0], [2.0, 1.0]])  # distances after each step
    r = losses.stop_rewards(rewards, stopped, final, 2.0, 3.0)
    assert r.tolist() == [[1.0, 2.0], [2.5, 1.0], [0.0, 0.0]]
    mask = torch.tensor([[True, True], [True, True], [False, True]])
    ret = losses.discounted_returns(r, mask, torch.tensor([0.0, 10.0]), 0.5)
    # agent 0 stopped at t=1: R1 = 2.5, R0 = 1 + 0.5 * 2.5; agent 1 truncated: bootstrap 10.
    assert ret[:, 0].tolist() == pytest.approx([2.25, 2.5, 0.0])
    assert ret[:, 1].tolist() == pytest.approx([2 + 0.5 * (1 + 0.5 * 5), 1 + 0.5 * 5, 5.0])


def test_a2c_loss_parts_and_gradients_are_finite() -> None:
    logits = torch.tensor([[[0.0, 0.0, INF]]], requires_grad=True)  # (1, 1, 3)
    values = torch.tensor([[1.0]], requires_grad=True)
    total, parts = losses.a2c_loss(logits, torch.tensor([[0]]), values, torch.tensor([[3.0]]),
                                   torch.tensor([[True]]), 0.5, 0.01)
    assert parts["policy"].item() == pytest.approx(math.log(2) * 2.0)  # -log(1/2) * (3 - 1)
    assert parts["critic"].item() == pytest.approx(4.0)
    assert parts["entropy"].item() == pytest.approx(math.log(2))
    assert total.item() == pytest.approx(2 * math.log(2) + 2.0 - 0.01 * math.log(2))
    total.backward()
    assert torch.isfinite(logits.grad).all() and values.grad.item() == pytest.approx(-2.0)
