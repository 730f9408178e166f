"""The OLC wired for a recurrent panoramic agent (the follower): what it reads from a batch and returns.

A batch carries the keys of :func:`~vlnkit.agents.objects.inputs.object_inputs` and the
candidates' ``candidate_rel_heading`` / ``candidate_rel_elevation`` (B, K); the room task
reads ``room_label`` (B,) (-1 unknown) when it is on. Each step reads only the first ``n``
object slots, n the batch's largest object count (REVERIE viewpoints average under 3 objects,
so most of the 32 slots are padding); the numbers are those of all N slots.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from vlnkit.agents.objects.augment import swap_same_category
from vlnkit.agents.objects.configuration_objects import ObjectModuleConfig
from vlnkit.agents.objects.heads import ObjectClassifier, RoomClassifier
from vlnkit.agents.objects.olc import OLC, angle_vector
from vlnkit.envs.object_instances import ROOM_CLASSES
from vlnkit.errors import ConfigError

Batch = dict[str, torch.Tensor]


@dataclass
class ReducedObjects:
    """One step's objects, cut to the first n slots (n = the batch's largest object count)."""

    red: torch.Tensor  # (B, n, S) reduced features, zeros on padding
    phi: torch.Tensor  # (B, n, 4) orientation encoding
    mask: torch.Tensor  # (B, n) bool real objects
    category: torch.Tensor  # (B, n) long mpcat40 ids
    slots: int  # N, the configured object slots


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

    def init_paths(self, lstm: nn.LSTMCell, key: nn.Linear) -> None:
        """With ``zero_init``: zero ``key``'s last S input columns (the object context of
        ``[feature; context]``) and, with the summary, ``lstm``'s last S input columns, so the
        agent's logits at initialisation are those of the same weights without objects."""
        if not self.config.zero_init:
            return
        s = self.size
        with torch.no_grad():
            key.weight[:, -s:].zero_()  # (H, S)
            if self.config.summary:
                lstm.weight_ih[:, -s:].zero_()  # (4H, S)

    def reduce(self, batch: Batch) -> ReducedObjects:
        """The batch's reduced objects (features augmented in training, when on)."""
        full = batch["object_mask"]  # (B, N)
        n = max(1, int(full.sum(1).max()))
        mask, category = full[:, :n], batch["object_category"][:, :n]  # (B, n) each
        feats = batch["object_features"][:, :n]  # (B, n, F)
        if self.training and self.config.augment > 0:
            feats = swap_same_category(feats, category, mask, self.config.augment)
        r = self.config.angle_repeat
        phi = angle_vector(batch["object_heading"][:, :n], batch["object_elevation"][:, :n], r)  # (B, n, 4r)
        red = self.olc.reducer(feats, batch["object_box"][:, :n], phi, mask)  # (B, n, S)
        return ReducedObjects(red, phi, mask, category, full.shape[1])

    def dropped(self, objects: ReducedObjects, drop: nn.Module) -> ReducedObjects:
        """``objects`` with dropout on the reduced features."""
        return ReducedObjects(drop(objects.red), objects.phi, objects.mask, objects.category, objects.slots)

    def summary(self, objects: ReducedObjects) -> torch.Tensor | None:
        """(B, S) object summary, or None when the switch is off."""
        return self.olc.object_summary(objects.red) if self.config.summary else None

    def candidates(self, objects: ReducedObjects, batch: Batch, context: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """Object context (B, K, S) of each candidate and its weights over the N object slots (B, K, N)."""
        phi_f = angle_vector(batch["candidate_rel_heading"], batch["candidate_rel_elevation"],
                             self.config.angle_repeat)  # (B, K, 4r)
        attended, weights = self.olc.contextualize(objects.red, objects.phi, phi_f, objects.mask, context)
        pad = objects.slots - weights.shape[-1]
        return attended, nn.functional.pad(weights, (0, pad))  # (B, K, S), (B, K, N)

    def aux_loss(self, objects: ReducedObjects, batch: Batch) -> torch.Tensor | None:
        """(B,) weighted object + room classification loss, or None when both are off."""
        total = None
        if self.objects is not None:
            total = self.config.object_weight * self.objects.loss(objects.red, objects.category, objects.mask)
        if self.rooms is not None:
            if "room_label" not in batch:
                raise ConfigError("ObjectModuleConfig.room_weight > 0, but the observation has no "
                                  "'room_label' (add RoomLabelObservation: vlnkit train --regions DIR)")
            room = self.config.room_weight * self.rooms.loss(objects.red, objects.mask, batch["room_label"])
            total = room if total is None else total + room
        return total
