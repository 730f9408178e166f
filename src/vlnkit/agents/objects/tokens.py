"""Object tokens for the cross-modal transformer (Ossandón 2023 sec. 4.6, "object transformer").

Each object of the panorama becomes a token ``LN(o_red + E_obj)``: its reduced feature (the
OLC's reducer over the name feature, box size and orientation ``[sin h, cos h, sin e, cos e]``
relative to the agent, widened to the transformer's ``hidden_size``) plus an object type
embedding. The tokens join the cross-modal layers' sequence beside the view tokens, so every
layer updates them and every other token attends to them; padding objects are masked out.
On their outputs ``q'``: object classification (two linear layers, mpcat40) and room
classification (two linear layers over the mean token), as :mod:`vlnkit.agents.objects.heads`.
"""

from __future__ import annotations

import torch
from torch import nn

from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig
from vlnkit.agents.objects.heads import ObjectClassifier, RoomClassifier
from vlnkit.agents.objects.olc import ObjectReducer, angle_vector
from vlnkit.envs.object_instances import ROOM_CLASSES
from vlnkit.errors import ConfigError

Batch = dict[str, torch.Tensor]


class ObjectTokens(nn.Module):
    """Object tokens (B, n, H) of a batch (n = its largest object count) and their auxiliary losses."""

    def __init__(self, config: ObjectModuleConfig, hidden: int) -> None:
        super().__init__()
        self.config = config
        self.reducer = ObjectReducer(config.feature_dim, hidden)
        self.kind = nn.Parameter(torch.zeros(hidden))  # (H,) E_obj
        self.norm = nn.LayerNorm(hidden, eps=1e-12)
        self.objects = ObjectClassifier(hidden) if config.object_weight > 0 else None
        self.rooms = RoomClassifier(hidden, len(ROOM_CLASSES)) if config.room_weight > 0 else None

    def forward(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Tokens (B, n, H) and their mask (B, n) of the first n object slots."""
        full = batch["object_mask"]  # (B, N)
        n = max(1, int(full.sum(1).max()))
        mask = full[:, :n]  # (B, n)
        phi = angle_vector(batch["object_heading"][:, :n], batch["object_elevation"][:, :n])  # (B, n, 4)
        feats, box = batch["object_features"][:, :n], batch["object_box"][:, :n]  # (B, n, F), (B, n, 2)
        red = self.reducer(feats, box, phi, mask)  # (B, n, H)
        return self.norm(red + self.kind), mask  # (B, n, H), (B, n)

    def aux_loss(self, out: torch.Tensor, mask: torch.Tensor, batch: Batch) -> torch.Tensor | None:
        """(B,) weighted object + room classification loss on output tokens (B, n, H); None when off."""
        total = None
        if self.objects is not None:
            category = batch["object_category"][:, : out.shape[1]]  # (B, n)
            total = self.config.object_weight * self.objects.loss(out, category, mask)
        if self.rooms is not None:
            if "room_label" not in batch:
                raise ConfigError("ObjectModuleConfig.room_weight > 0, but the observation has no "
                                  "'room_label' (add RoomLabelObservation: vlnkit train --regions DIR)")
            room = self.config.room_weight * self.rooms.loss(out, mask, batch["room_label"])
            total = room if total is None else total + room
        return total
