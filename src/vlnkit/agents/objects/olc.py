"""Object and Language Contextualization (OLC, Ossandón 2023 sec. 4.5) for recurrent agents.

Inputs per step: N objects with features ``o`` (B, N, F), box sizes (B, N, 2) and
orientations ``phi_o`` (B, N, A) = [sin h, cos h, sin e, cos e] of the box centre relative
to the agent, repeated ``angle_repeat`` times (A = 4 r; the thesis builds on EnvDrop, whose
angle feature is these four values repeated 32 times, 128-d), a mask (B, N); K candidate
orientations ``phi_f`` (B, K, A); a navigation context ``c`` (B, C) (the follower's
instruction-aware state ``h_tilde``).

The repetition matters for the heading similarity: ``phi_f^T W_gamma phi_o`` with 128-d
angles is ``phi4_f^T (sum of W_gamma's 32 x 32 blocks of 4 x 4) phi4_o``, an effective 4 x 4
matrix whose entries start ~5x larger and move ~1000x faster per optimizer step than a 4 x 4
``W_gamma``'s. With 4-d angles (``angle_repeat`` 1) ``W_gamma`` stayed at its initial size
(entries within +-0.5 after 700 iterations at lr 5e-4), so gamma stayed near uniform over the
objects and no candidate singled out the objects in its direction.

* object feature reducer: ``o' = W_1 o`` (the thesis's 1x1 convolution, a linear map on a
  vector), ``o_red = W_r [o'; phi_o]`` (eq. 4.10-4.11);
* object summary ``o_bar = W_s flatten(o_red)`` (eq. 4.12);
* connectionwise object heading similarity ``gamma_{j,i} = softmax_i(phi_f_j^T W_gamma phi_o_i)``,
  ``o_hat_{j,i} = gamma_{j,i} o_red_i`` (eq. 4.14-4.15);
* connectionwise object attention ``softmax_i(o_hat_{j,i} W_phi c)``, ``o_tilde_j`` its
  weighted sum of ``o_hat_{j,i}`` (eq. 4.16-4.17).

Computed without the (B, K, N, S) tensor ``o_hat``: ``o_hat_{j,i} W_phi c = gamma_{j,i} (o_red_i
W_phi c)`` and ``o_tilde_j = sum_i (phi_{j,i} gamma_{j,i}) o_red_i``, the same numbers ~K times
cheaper. Padding objects have ``o_red = 0``, so the summary may read only the first ``n <= N``
slots (``W_s``'s first ``n * S`` columns): agents pass the batch's largest object count.

Switched off, heading similarity leaves ``o_hat = o_red`` and attention becomes the mean over
the objects. Padding objects never receive weight; a viewpoint without objects yields zeros.
"""

from __future__ import annotations

import torch
from torch import nn

from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig

MASKED = -1e4  # score of padding objects: exp() underflows to exactly 0 beside any real score


def angle_vector(heading: torch.Tensor, elevation: torch.Tensor, repeat: int = 1) -> torch.Tensor:
    """(..., 4 repeat) [sin h, cos h, sin e, cos e] of angles (...), repeated ``repeat`` times."""
    phi = torch.stack([heading.sin(), heading.cos(), elevation.sin(), elevation.cos()], dim=-1)  # (..., 4)
    return phi if repeat == 1 else phi.repeat(*([1] * heading.dim()), repeat)  # (..., 4 repeat)


def masked_softmax(scores: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Softmax over the last axis of ``scores`` (..., N) where ``mask`` (..., N); all-masked rows -> 0."""
    w = torch.softmax(scores.masked_fill(~mask, MASKED), dim=-1)  # (..., N)
    return w * mask.to(w.dtype)  # (..., N)


class ObjectReducer(nn.Module):
    """o_red = W_r [W_1 [o; box size]; phi_o] (B, N, S), zeros on padding; phi_o is ``angle_dim`` wide."""

    def __init__(self, feature_dim: int, size: int, angle_dim: int = 4) -> None:
        super().__init__()
        self.project = nn.Linear(feature_dim + 2, size)  # the 1x1 convolution of eq. 4.10 (+ box size)
        self.reduce = nn.Linear(size + angle_dim, size)  # W_r of eq. 4.11

    def forward(self, features: torch.Tensor, box: torch.Tensor, phi: torch.Tensor,
                mask: torch.Tensor) -> torch.Tensor:
        """features (B, N, F), box (B, N, 2), phi (B, N, A), mask (B, N) -> (B, N, S)."""
        o = torch.relu(self.project(torch.cat([features, box], dim=-1)))  # (B, N, S)
        red = self.reduce(torch.cat([o, phi], dim=-1))  # (B, N, S)
        return red * mask.unsqueeze(-1).to(red.dtype)  # (B, N, S)


class OLC(nn.Module):
    """The OLC module (see the module docstring); ``context_dim`` is C of the navigation context."""

    def __init__(self, config: ObjectModuleConfig, context_dim: int) -> None:
        super().__init__()
        self.config = config
        n, s, a = config.max_objects, config.size, 4 * config.angle_repeat
        self.reducer = ObjectReducer(config.feature_dim, s, a)
        self.summary = nn.Linear(n * s, s) if config.summary else None  # W_s
        self.w_gamma = nn.Linear(a, a, bias=False) if config.heading_similarity else None
        self.w_phi = nn.Linear(context_dim, s, bias=False) if config.object_attention else None

    def object_summary(self, red: torch.Tensor) -> torch.Tensor:
        """(B, S) o_bar of reduced objects (B, n, S), n <= N the first slots; needs ``summary`` on."""
        if self.summary is None:
            raise RuntimeError("OLC.object_summary: the summary switch is off")
        flat = red.flatten(1)  # (B, n * S)
        weight = self.summary.weight[:, : flat.shape[1]]  # (S, n * S): padding slots add nothing
        return torch.tanh(nn.functional.linear(flat, weight, self.summary.bias))  # (B, S)

    def contextualize(self, red: torch.Tensor, phi_o: torch.Tensor, phi_f: torch.Tensor,
                      mask: torch.Tensor, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-candidate object context (B, K, S) and the weight each candidate gave each object (B, K, N).

        red (B, N, S), phi_o (B, N, A), phi_f (B, K, A), mask (B, N), context (B, C)."""
        b, k, n = phi_f.shape[0], phi_f.shape[1], red.shape[1]
        m = mask[:, None, :].expand(b, k, n)  # (B, K, N)
        if self.w_gamma is not None:
            sim = self.w_gamma(phi_f) @ phi_o.transpose(1, 2)  # (B, K, N)
            gamma = masked_softmax(sim, m)  # (B, K, N)
        else:
            gamma = m.to(red.dtype)  # (B, K, N): o_hat = o_red
        if self.w_phi is not None:
            relevance = (red @ self.w_phi(context).unsqueeze(-1)).squeeze(-1)  # (B, N) o_red_i W_phi c
            weights = masked_softmax(gamma * relevance[:, None, :], m)  # (B, K, N) eq. 4.16
        else:
            weights = m.to(red.dtype) / m.sum(-1, keepdim=True).clamp(min=1)  # (B, K, N) mean
        effective = weights * gamma  # (B, K, N): o_tilde_j = sum_i effective_ji o_red_i
        return effective @ red, effective  # (B, K, S), (B, K, N)
