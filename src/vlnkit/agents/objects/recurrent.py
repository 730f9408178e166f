"""The OLC wired for a recurrent panoramic agent (the follower): what it reads from a batch and returns.

A batch carries the keys of :func:`~vlnkit.agents.objects.inputs.object_inputs` and the
candidates' ``candidate_rel_heading`` / ``candidate_rel_elevation`` (B, K); the room task
reads ``room_label`` (B,) (-1 unknown) when it is on.
"""

from __future__ import annotations

import torch
from torch import nn

from vlnkit.agents.objects.augment import swap_same_category
from vlnkit.agents.objects.aux import ObjectClassifier, RoomClassifier
from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig
from vlnkit.agents.objects.olc import OLC, angle_vector
from vlnkit.envs.object_instances import ROOM_CLASSES
from vlnkit.errors import ConfigError

Batch = dict[str, torch.Tensor]


class RecurrentOLC(nn.Module):
    """Reduced objects, their summary, per-candidate object context and the auxiliary losses."""

    def __init__(self, config: ObjectModuleConfig, context_dim: int) -> None:
        super().__init__()
        self.config = config
        self.olc = OLC(config, context_dim)
        self.objects = ObjectClassifier(config.size) if config.object_weight > 0 else None
        self.rooms = RoomClassifier(config.size, len(ROOM_CLASSES)) if config.room_weight > 0 else None

    @property
    def size(self) -> int:
        """S, the size of the summary and of each candidate's object context."""
        return self.config.size

    def reduce(self, batch: Batch) -> torch.Tensor:
        """(B, N, S) reduced objects of the batch (features augmented in training, when on)."""
        mask = batch["object_mask"]  # (B, N)
        feats = batch["object_features"]  # (B, N, F)
        if self.training and self.config.augment > 0:
            feats = swap_same_category(feats, batch["object_category"], mask, self.config.augment)
        phi = angle_vector(batch["object_heading"], batch["object_elevation"])  # (B, N, 4)
        return self.olc.reducer(feats, batch["object_box"], phi, mask)  # (B, N, S)

    def summary(self, red: torch.Tensor) -> torch.Tensor | None:
        """(B, S) object summary, or None when the switch is off."""
        return self.olc.object_summary(red) if self.config.summary else None

    def candidates(self, red: torch.Tensor, batch: Batch, context: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """Object context (B, K, S) of each candidate and its weights over the objects (B, K, N)."""
        phi_o = angle_vector(batch["object_heading"], batch["object_elevation"])  # (B, N, 4)
        phi_f = angle_vector(batch["candidate_rel_heading"], batch["candidate_rel_elevation"])  # (B, K, 4)
        return self.olc.contextualize(red, phi_o, phi_f, batch["object_mask"], context)

    def aux_loss(self, red: torch.Tensor, batch: Batch) -> torch.Tensor | None:
        """(B,) weighted object + room classification loss, or None when both are off."""
        total = None
        if self.objects is not None:
            total = self.config.object_weight * self.objects.loss(red, batch["object_category"],
                                                                  batch["object_mask"])
        if self.rooms is not None:
            if "room_label" not in batch:
                raise ConfigError("ObjectModuleConfig.room_weight > 0, but the observation has no "
                                  "'room_label' "
                                  "(add RoomLabelObservation: vlnkit train --regions DIR)")
            room = self.config.room_weight * self.rooms.loss(red, batch["object_mask"],
                                                             batch["room_label"])
            total = room if total is None else total + room
        return total
