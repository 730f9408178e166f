"""A path's facts as an ordered list of steps to narrate, and the grounded words for its things."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vlnkit.datasets.procedural.config import InstructionConfig
from vlnkit.datasets.procedural.facts import Landmark, PathFacts, RoomChange, Stairs, Turn
from vlnkit.datasets.procedural.index import HouseIndex
from vlnkit.datasets.procedural.templates import chance, pick
from vlnkit.datasets.procedural.vocabulary import DOOR_NOUNS, indefinite, ordinal

STEP_KINDS = ("turn", "walk", "exit", "enter", "stairs", "pass", "stop")


@dataclass(frozen=True)
class Step:
    """One thing to narrate, in path order: a turn, a straight walk, a room change, stairs, the stop."""

    kind: str  # one of STEP_KINDS
    turn: Turn | None = None
    moves: tuple[int, ...] = ()  # walk: the moves of the straight leg
    change: RoomChange | None = None  # exit / enter
    stairs: Stairs | None = None
    landmarks: tuple[Landmark, ...] = ()  # walk / pass: the landmarks passed on its moves


@dataclass
class RenderContext:
    """What one rendering of one path reads and what it has said so far."""

    ix: HouseIndex
    facts: PathFacts
    rng: np.random.Generator
    cfg: InstructionConfig
    chosen: set[int] = field(default_factory=set)  # landmark object ids this rendering names
    mentioned: set[int] = field(default_factory=set)  # object ids already named
    door_form: set[int] = field(default_factory=set)  # moves whose change says "the second door on ..."
    goal_named: bool = False  # whether the goal room has been named yet
    must_move: bool = False  # the path has no turn or room change: keep its walks

    def drop(self, extra: float = 0.0) -> bool:
        """Whether to leave out an optional detail this time."""
        return chance(self.rng, min(0.95, self.cfg.detail_dropout + extra))

    def room_of_move(self, move: int) -> str:
        """The kind of the room a move starts in."""
        vp = self.ix.viewpoint(self.facts.moves[move].start)
        return self.ix.room(vp.room_id).kind

    def room(self, room_id: int) -> str:
        """The words for a room: its kind."""
        return self.ix.room(room_id).kind


def plan_steps(facts: PathFacts) -> list[Step]:
    """The steps of a path in order: turns, straight legs, room changes, stairs, then the stop."""
    by_move: dict[int, list[Landmark]] = {}
    for lm in facts.landmarks:
        by_move.setdefault(lm.move, []).append(lm)
    steps: list[Step] = []
    leg: list[int] = []
    for m in facts.moves:
        turn = facts.turn_at(m.index)
        if turn is not None and turn.direction != "straight":
            _flush(steps, leg, by_move)
            steps.append(Step("turn", turn=turn))
        change, stairs = facts.change_on(m.index), facts.stairs_from(m.index)
        if change is None and not facts.climbing(m.index):
            leg.append(m.index)
            continue
        _flush(steps, leg, by_move)
        passed = by_move.get(m.index, [])
        before = tuple(lm for lm in passed if change is not None and lm.room_id == change.from_room)
        after = tuple(lm for lm in passed if lm not in before)
        if before:
            steps.append(Step("pass", landmarks=before))
        if change is not None:
            steps.append(Step("exit" if change is facts.changes[0] else "enter", change=change))
        if stairs is not None:
            steps.append(Step("stairs", stairs=stairs))
        if after:
            steps.append(Step("pass", landmarks=after))
    _flush(steps, leg, by_move)
    steps.append(Step("stop"))
    return steps


def _flush(steps: list[Step], leg: list[int], by_move: dict[int, list[Landmark]]) -> None:
    """Close the straight leg being gathered, if any, as a walk step."""
    if leg:
        marks = tuple(lm for k in leg for lm in by_move.get(k, ()))
        steps.append(Step("walk", moves=tuple(leg), landmarks=marks))
        leg.clear()


def choose_landmarks(ctx: RenderContext, most: int) -> set[int]:
    """Up to `most` landmarks, favouring distinctive ones, each kept or dropped at random."""
    ranked = sorted(ctx.facts.landmarks, key=lambda lm: -lm.score)
    out: set[int] = set()
    for lm in ranked:
        if len(out) < most and not ctx.drop():
            out.add(lm.object_id)
    return out


def absorbed_steps(ctx: RenderContext, steps: Sequence[Step], p_first: float, p_more: float) -> set[int]:
    """Steps a counted-door phrase ("take the second door on your left") replaces; marks ctx.door_form."""
    skip: set[int] = set()
    for i, step in enumerate(steps):
        ch = step.change
        if ch is None or ch.approach is None or ch.door_ordinal is None:
            continue
        if not chance(ctx.rng, p_more if ch.door_ordinal > 1 else p_first):
            continue
        j = _turn_step(steps, i, ch.approach)
        if j is None or any(steps[k].kind != "walk" or ctx.chosen & _ids(steps[k]) for k in range(j + 1, i)):
            continue
        skip |= {j, *range(j + 1, i)}
        ctx.door_form.add(ch.move)
    return skip


def _turn_step(steps: Sequence[Step], before: int, at: int) -> int | None:
    """Index of the turn step at path position `at`, searching back from `before`."""
    for j in range(before - 1, -1, -1):
        turn = steps[j].turn
        if turn is not None and turn.at == at:
            return j
    return None


def _ids(step: Step) -> set[int]:
    """Object ids of a step's landmarks."""
    return {lm.object_id for lm in step.landmarks}


def object_phrase(ctx: RenderContext, object_id: int, definite: bool = True) -> str:
    """How to name an object: "the blue sofa", sometimes "the sofa" when that is unambiguous."""
    obj = ctx.ix.obj(object_id)
    short = ctx.ix.short(obj)
    name = short if short is not None and chance(ctx.rng, 0.3) else obj.name
    ctx.mentioned.add(object_id)
    return f"the {name}" if definite else indefinite(name)


def and_join(parts: Sequence[str]) -> str:
    """"a", "a and b", "a, b and c"."""
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def door_noun(ctx: RenderContext, style: str | None) -> str:
    """The words for a door: its distinctive style when it has one ("red arched door")."""
    if style and style != "plain":
        return f"{style} door"
    return pick(ctx.rng, DOOR_NOUNS)


def counted_door(ctx: RenderContext, ch: RoomChange) -> str:
    """A door by its count on one side: "the second door on your left"."""
    assert ch.door_ordinal is not None and ch.door_side is not None  # only called for counted doors
    noun = door_noun(ctx, ch.door_style) if ch.door_style not in (None, "plain") else "door"
    side = pick(ctx.rng, ("your", "the"))
    if ch.door_ordinal == 1 and (chance(ctx.rng, 0.5) or noun != "door"):
        return f"the {noun} on {side} {ch.door_side}"
    return f"the {ordinal(ch.door_ordinal)} {noun} on {side} {ch.door_side}"


def mark_goal(ctx: RenderContext, ch: RoomChange) -> None:
    """Note that the goal room is named, when this change enters it for the last time."""
    if ch is ctx.facts.changes[-1]:
        ctx.goal_named = True
