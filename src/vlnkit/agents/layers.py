"""Neural building blocks shared by the learned agents: word embeddings, instruction encoder, attention."""

from __future__ import annotations

import torch
from torch import nn

from vlnkit.agents.text import PAD, Vocabulary, embedding_matrix


def word_embedding(vocab: Vocabulary, size: int, *, glove_init: bool, freeze: bool = False) -> nn.Embedding:
    """An embedding over ``vocab``; with ``glove_init`` (size 50) rows start as GloVe vectors.

    Words GloVe lacks get small random vectors seeded from torch's RNG, so the whole model is
    reproducible under ``torch.manual_seed``.
    """
    emb = nn.Embedding(len(vocab), size, padding_idx=PAD)
    if glove_init:
        seed = int(torch.randint(0, 2**31 - 1, ()).item())
        with torch.no_grad():
            emb.weight.copy_(torch.from_numpy(embedding_matrix(vocab, seed=seed)))
    emb.weight.requires_grad_(not freeze)
    return emb


class SoftDotAttention(nn.Module):
    """Luong attention: scores ``context . W q``; with ``tilde``, ``tanh(W' [attended; q])`` out."""

    def __init__(self, query_dim: int, context_dim: int, *, tilde: bool = True) -> None:
        super().__init__()
        self.linear_in = nn.Linear(query_dim, context_dim, bias=False)
        self.linear_out = nn.Linear(query_dim + context_dim, query_dim, bias=False) if tilde else None

    def forward(self, query: torch.Tensor, context: torch.Tensor, mask: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Query (B, Q) or (B, T, Q), context (B, N, C), mask (B, N) True = attend -> (out, weights)."""
        single = query.dim() == 2
        q = query.unsqueeze(1) if single else query  # (B, T, Q)
        scores = self.linear_in(q) @ context.transpose(1, 2)  # (B, T, N)
        if mask is not None:
            scores = scores.masked_fill(~mask[:, None, :], float("-inf"))  # (B, T, N)
        weights = torch.softmax(scores, dim=-1)  # (B, T, N)
        out = weights @ context  # (B, T, C)
        if self.linear_out is not None:
            out = torch.tanh(self.linear_out(torch.cat([out, q], dim=-1)))  # (B, T, Q)
        return (out.squeeze(1), weights.squeeze(1)) if single else (out, weights)


def flip_index(lengths: torch.Tensor, width: int) -> torch.Tensor:
    """(B, L) index reversing each row's first ``lengths[b]`` positions (the rest stay put)."""
    t = torch.arange(width, device=lengths.device)  # (L,)
    n = lengths.to(t.device)[:, None]  # (B, 1)
    return torch.where(t < n, n - 1 - t, t)  # (B, L), an involution


class MaskedLSTM(nn.Module):
    """A (bi-)LSTM over padded sequences, exact without packing.

    The forward direction runs over the padded rows (padding only follows the real steps);
    the backward direction runs forward over each row reversed within its length. This is
    about 3x faster on CPU than packed sequences, whose backward pass slices per step.
    """

    def __init__(self, input_size: int, hidden_size: int, *, bidirectional: bool) -> None:
        super().__init__()
        per_direction = hidden_size // 2 if bidirectional else hidden_size
        self.forward_lstm = nn.LSTM(input_size, per_direction, batch_first=True)
        self.backward_lstm = nn.LSTM(input_size, per_direction, batch_first=True) if bidirectional else None

    def forward(self, x: torch.Tensor, lengths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, L, E), lengths (B,) >= 1 -> outputs (B, L, H) (zeros on padding), last states (B, H)."""
        b, width = x.shape[:2]
        rows = torch.arange(b, device=x.device)  # (B,)
        last = (lengths.to(x.device) - 1).clamp(min=0)  # (B,)
        out, _ = self.forward_lstm(x)  # (B, L, H / dirs)
        final = out[rows, last]  # (B, H / dirs) after the last real step
        if self.backward_lstm is not None:
            flip = flip_index(lengths, width).to(x.device)[:, :, None]  # (B, L, 1)
            rev, _ = self.backward_lstm(x.gather(1, flip.expand_as(x)))  # (B, L, H / 2)
            rev = rev.gather(1, flip.expand(-1, -1, rev.shape[-1]))  # (B, L, H / 2) back in order
            out = torch.cat([out, rev], dim=-1)  # (B, L, H)
            final = torch.cat([final, rev[:, 0]], dim=-1)  # (B, H): the backward pass ends at step 0
        mask = torch.arange(width, device=x.device) < lengths.to(x.device)[:, None]  # (B, L)
        return out * mask[:, :, None], final


class StateInit(nn.Module):
    """The decoder's initial (h0, c0) from an encoder's last states: ``tanh(W_h s)``, ``W_c s``.

    (nn.LSTM exposes no per-row final cell state without packing, so c0 is learned from s too.)
    """

    def __init__(self, size: int) -> None:
        super().__init__()
        self.h = nn.Linear(size, size)
        self.c = nn.Linear(size, size)

    def forward(self, last: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """last (B, H) -> h0 (B, H), c0 (B, H)."""
        return torch.tanh(self.h(last)), self.c(last)


class InstructionEncoder(nn.Module):
    """Embedding -> (Bi-)LSTM over the instruction: context (B, L, H) and the decoder's (h0, c0)."""

    def __init__(self, embedding: nn.Embedding, hidden_size: int, *, bidirectional: bool,
                 dropout: float) -> None:
        super().__init__()
        self.embedding = embedding
        self.lstm = MaskedLSTM(embedding.embedding_dim, hidden_size, bidirectional=bidirectional)
        self.init = StateInit(hidden_size)
        self.drop = nn.Dropout(dropout)

    def forward(self, ids: torch.Tensor, lengths: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """ids (B, L), lengths (B,) -> context (B, L, H), h0 (B, H), c0 (B, H)."""
        x = self.drop(self.embedding(ids))  # (B, L, E)
        ctx, last = self.lstm(x, lengths)  # (B, L, H), (B, H)
        h0, c0 = self.init(last)  # (B, H) each
        return self.drop(ctx), h0, c0
