"""Shared neural blocks: the packing-free masked LSTM and soft-dot attention."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from vlnkit.agents.layers import MaskedLSTM, SoftDotAttention, flip_index


def test_flip_index_reverses_within_each_length() -> None:
    assert flip_index(torch.tensor([3, 1, 4]), 4).tolist() == [[2, 1, 0, 3], [0, 1, 2, 3], [3, 2, 1, 0]]


def test_masked_lstm_equals_a_packed_bidirectional_lstm() -> None:
    torch.manual_seed(0)
    masked = MaskedLSTM(5, 8, bidirectional=True)
    packed = nn.LSTM(5, 4, batch_first=True, bidirectional=True)
    with torch.no_grad():
        for name, value in masked.forward_lstm.named_parameters():
            getattr(packed, name).copy_(value)
        for name, value in masked.backward_lstm.named_parameters():  # type: ignore[union-attr]
            getattr(packed, f"{name}_reverse").copy_(value)
    x = torch.randn(3, 6, 5)
    lengths = torch.tensor([6, 2, 4])
    out, last = masked(x, lengths)  # (3, 6, 8), (3, 8)
    ref, (h, _) = packed(pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False))
    ref, _ = pad_packed_sequence(ref, batch_first=True, total_length=6)  # (3, 6, 8) zeros on padding
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(last, torch.cat([h[0], h[1]], dim=-1))
    longer, _ = masked(torch.cat([x, torch.randn(3, 2, 5)], dim=1), lengths)  # more padding changes nothing
    torch.testing.assert_close(longer[:, :6], out)


def test_soft_dot_attention_ignores_masked_positions() -> None:
    torch.manual_seed(0)
    attention = SoftDotAttention(4, 6)
    context = torch.randn(2, 5, 6)
    mask = torch.tensor([[True, True, False, False, False], [True] * 5])
    out, weights = attention(torch.randn(2, 4), context, mask)  # (2, 4), (2, 5)
    assert out.shape == (2, 4) and weights.shape == (2, 5)
    assert weights[0, 2:].eq(0).all() and torch.allclose(weights.sum(-1), torch.ones(2))
    many, many_weights = attention(torch.randn(2, 3, 4), context, mask)  # a query per step
    assert many.shape == (2, 3, 4) and many_weights.shape == (2, 3, 5)
