"""Scene perception to text: per candidate direction, the objects seen, where they are, how far, and S_d.

Two sources of objects, one output (:class:`Candidate`): on procedural houses the renderer's
instance map (:func:`frame_objects`), on real nav-graph worlds the REVERIE boxes of the view
that sees the candidate (:func:`reverie_objects`). Both say for each object which side of the
view it is on (left / in front / right, by thirds of the image) and whether it is near or far
(depth under ``NEAR_M`` on renders; a box over ``NEAR_AREA`` pixels on REVERIE's 640 x 480
views). :func:`noisy` models a detector: missed objects and false ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vlnkit.agents.llm_navigator.directions import describe_direction, plain_direction
from vlnkit.scenes.objects import ViewpointObject
from vlnkit.scenes.procedural.house import House
from vlnkit.scenes.procedural.render import Frame

NEAR_M = 2.5  # metres: nearer objects are "near"
NEAR_AREA = 20_000.0  # pixels of a 640 x 480 REVERIE box: larger ones are "near"
REVERIE_WIDTH = 640
MIN_PIXELS = 6  # an object covering fewer pixels of a render is not seen
FALSE_NAMES = ("chair", "table", "plant", "lamp", "picture", "door", "sofa", "cabinet", "bed", "sink")


@dataclass(frozen=True)
class SeenObject:
    """One object in a candidate's view: its name, side of the view, near or far."""

    name: str
    side: str  # "left", "ahead", "right"
    near: bool

    def text(self) -> str:
        """``"blue sofa (near left)"``."""
        return f"{self.name} ({'near' if self.near else 'far'} {self.side})"


@dataclass
class Candidate:
    """A direction the agent may take: where, what it shows, and what the env needs to go there."""

    angle: float  # relative heading, radians, + right
    distance: float  # metres (0 for actions that do not move)
    objects: list[SeenObject] = field(default_factory=list)
    room: str | None = None  # the room the view looks into, where known
    feature: np.ndarray | None = None  # (F,) view feature for LDR's similarity
    target: int = -1  # env-specific: nav-graph candidate slot, or waypoint index
    label: str = ""  # robot mode: the action's name

    def text(self, number: int, direction_text: bool, max_objects: int) -> str:
        """One line of the prompt describing this candidate."""
        if self.label:
            where = self.label
        else:
            where = describe_direction(self.angle) if direction_text else plain_direction(self.angle)
            where += f", {self.distance:.2f} m"
        seen = ", ".join(o.text() for o in self.objects[:max_objects]) or "nothing recognisable"
        room = f"; room: {self.room}" if self.room else ""
        return f"[{number}] {where}; sees {seen}{room}"


def _side(x_fraction: float) -> str:
    return "left" if x_fraction < 1 / 3 else ("right" if x_fraction > 2 / 3 else "ahead")


def frame_objects(frame: Frame, house: House) -> list[SeenObject]:
    """The objects of a render, largest first, from its instance and depth maps."""
    inst = frame.instance.ravel()  # (H*W,) object_id + 1, 0 elsewhere
    counts = np.bincount(inst)
    labels = [k for k in np.argsort(-counts).tolist() if k > 0 and counts[k] >= MIN_PIXELS]
    by_id = {o.object_id: o for o in house.objects}
    w = frame.camera.width
    cols = np.tile(np.arange(w), frame.camera.height)  # (H*W,)
    out = []
    for label in labels:
        obj = by_id.get(label - 1)
        if obj is None:
            continue
        mask = inst == label
        depth = float(np.median(frame.depth.ravel()[mask]))
        out.append(SeenObject(obj.name, _side(float(cols[mask].mean()) / w), depth < NEAR_M))
    return out


def frame_room(frame: Frame, house: House) -> str | None:
    """The room type most of the view's far surfaces face (the renderer's room map), if any."""
    band = frame.room[frame.camera.height // 3 : 2 * frame.camera.height // 3]  # (h, W) room_id + 1
    ids = band[band > 0]
    if ids.size == 0:
        return None
    room_id = int(np.bincount(ids).argmax()) - 1
    kinds = {r.room_id: r.kind for r in house.rooms}
    return kinds.get(room_id)


def reverie_objects(objects: Sequence[ViewpointObject], view: int) -> list[SeenObject]:
    """The REVERIE objects annotated in discretized view ``view`` (0..35) of a viewpoint, largest first."""
    found = []
    for o in objects:
        for ix, (x, _, w, h) in zip(o.view_indices, o.boxes, strict=True):
            if ix == view:
                found.append(
                    (w * h, SeenObject(o.name, _side((x + w / 2) / REVERIE_WIDTH), w * h > NEAR_AREA))
                )
    found.sort(key=lambda item: -item[0])
    return [s for _, s in found]


def noisy(objects: list[SeenObject], rng: np.random.Generator, p: float) -> list[SeenObject]:
    """A detector's view: each object missed with probability ``p``, a false one added with ``p / 2``."""
    if p <= 0:
        return objects
    kept = [o for o in objects if rng.random() >= p]
    if rng.random() < p / 2:
        name = str(FALSE_NAMES[int(rng.integers(len(FALSE_NAMES)))])
        kept.append(SeenObject(name, str(rng.choice(["left", "ahead", "right"])), bool(rng.random() < 0.5)))
    return kept

