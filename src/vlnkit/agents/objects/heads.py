"""Auxiliary object and room classification (Ossandón 2023 sec. 4.5.5 and 4.6.2).

* object classification: two linear layers over each reduced object feature, cross-entropy
  over the mpcat40 categories (eq. 4.19), averaged over an agent's real objects;
* room classification: two linear layers over the mean reduced object feature, cross-entropy
  over room types (eq. 4.21); agents whose viewpoint has no room label (-1) add nothing.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vlnkit.envs.object_instances import NUM_CATEGORIES


def _two_layers(size: int, classes: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(size, size), nn.ReLU(), nn.Linear(size, classes))


class ObjectClassifier(nn.Module):
    """mpcat40 category logits of reduced objects, and the per-agent loss."""

    def __init__(self, size: int, classes: int = NUM_CATEGORIES) -> None:
        super().__init__()
        self.head = _two_layers(size, classes)

    def loss(self, red: torch.Tensor, category: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B,) mean cross-entropy over each agent's real objects (0 without any): red (B, N, S)."""
        logits = self.head(red)  # (B, N, C)
        ce = F.cross_entropy(logits.flatten(0, 1), category.flatten(), reduction="none")  # (B*N,)
        m = mask.to(ce.dtype)  # (B, N)
        return (ce.view_as(m) * m).sum(1) / m.sum(1).clamp(min=1)  # (B,)


class RoomClassifier(nn.Module):
    """Room-type logits from the mean reduced object feature, and the per-agent loss."""

    def __init__(self, size: int, classes: int) -> None:
        super().__init__()
        self.head = _two_layers(size, classes)

    def loss(self, red: torch.Tensor, mask: torch.Tensor, room: torch.Tensor) -> torch.Tensor:
        """(B,) cross-entropy of each agent's room (0 where ``room`` is -1 or no object is seen)."""
        m = mask.to(red.dtype)  # (B, N)
        mean = (red * m.unsqueeze(-1)).sum(1) / m.sum(1, keepdim=True).clamp(min=1)  # (B, S)
        known = (room >= 0) & mask.any(1)  # (B,)
        ce = F.cross_entropy(self.head(mean), room.clamp(min=0), reduction="none")  # (B,)
        return ce * known.to(ce.dtype)  # (B,)
