"""V-mat (VIM-Net section 4.1): the objects in view against the next expected landmark entity.

A view (or an action target's view) is described by its REVERIE objects as the env's object
builder pools them (``[area-weighted mean GloVe name vector (50) | covered area | log(1 + count)]``,
:class:`~vlnkit.agents.encoders.ObjectFeatureObservation`, itself built on
:class:`~vlnkit.envs.object_obs.ObjectObservation`'s per-view names, areas and counts). The
landmark is the GloVe vector of the entity's head noun. :class:`VisualMatcher` is the
controller ``Psi_t(s_t, h_{t-1})`` in (0, 1): has the aimed landmark been reached (is it in view).

Documented edge cases: a view with no objects (count 0) scores 0, and so does every view when
the sub-instruction names no landmark: V-mat abstains and the action rests on T-mat and the
follower.
"""

from __future__ import annotations

import torch
from torch import nn

from vlnkit.agents.encoders import OBJECT_DIM
from vlnkit.agents.text import GLOVE_DIM


class VisualMatcher(nn.Module):
    """Psi(s, h_{t-1}): does a view's pooled objects (B, N, OBJECT_DIM) show the landmark (B, 50)."""

    def __init__(self, hidden_size: int, embed: int = 64) -> None:
        super().__init__()
        self.objects = nn.Linear(OBJECT_DIM, embed)
        self.landmark = nn.Linear(GLOVE_DIM, embed)
        self.state = nn.Linear(hidden_size, embed)
        self.out = nn.Sequential(nn.Linear(3 * embed + 1, embed), nn.ReLU(), nn.Linear(embed, 1))

    def forward(self, objects: torch.Tensor, landmark: torch.Tensor, has_landmark: torch.Tensor,
                h: torch.Tensor) -> torch.Tensor:
        """(B, N) scores in (0, 1); 0 where a view has no objects or there is no landmark (B,)."""
        names = objects[..., :GLOVE_DIM]  # (B, N, 50)
        cos = nn.functional.cosine_similarity(names, landmark[:, None], dim=-1, eps=1e-6)  # (B, N)
        o = torch.tanh(self.objects(objects))  # (B, N, E)
        e = torch.tanh(self.landmark(landmark))[:, None].expand_as(o)  # (B, N, E)
        s = torch.tanh(self.state(h))[:, None].expand_as(o)  # (B, N, E)
        score = torch.sigmoid(self.out(torch.cat([o * e, e, s, cos[..., None]], -1)).squeeze(-1))  # (B, N)
        seen = objects[..., OBJECT_DIM - 1] > 0  # (B, N) log(1 + count) > 0: some object in view
        return score * (seen & has_landmark[:, None]).to(score.dtype)  # (B, N)
