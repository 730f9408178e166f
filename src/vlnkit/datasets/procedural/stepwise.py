"""Step-by-step styles: R2R-like instructions, and object-focused ones that anchor every step on an object."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from vlnkit.datasets.procedural.facts import Landmark
from vlnkit.datasets.procedural.plan import (
    RenderContext,
    Step,
    absorbed_steps,
    and_join,
    choose_landmarks,
    counted_door,
    door_noun,
    mark_goal,
    object_phrase,
    plan_steps,
)
from vlnkit.datasets.procedural.templates import Clause, chance, join_clauses, pick, pick_phrase
from vlnkit.datasets.procedural.vocabulary import (
    ENTER_PHRASES,
    EXIT_PHRASES,
    MOVE_VERBS,
    OTHER_ROOM_PREPS,
    PASS_PREPS,
    RELATION_WORDS,
    ROOM_WALK_PREPS,
    STAIRS_PHRASES,
    STOP_VERBS,
    STRAIGHT_PHRASES,
    TOWARD_PREPS,
    TURN_PHRASES,
    in_room,
    into_room,
    metres,
    ordinal,
)

Renderer = Callable[[RenderContext, Step], "Clause | None"]
_DOOR_VERBS = (("take", ""), ("go", "through"), ("walk", "through"), ("head", "through"))


def render_r2r(ctx: RenderContext) -> str:
    """An R2R-like instruction: a few sentences, the main turns and rooms, a landmark or two, the stop."""
    ctx.chosen = choose_landmarks(ctx, ctx.cfg.max_landmarks)
    return _render(ctx, _R2R, p_first=0.4, p_more=0.8)


def render_object(ctx: RenderContext) -> str:
    """An object-focused instruction: every step it can is said by the object where it happens."""
    ranked = sorted(ctx.facts.landmarks, key=lambda lm: -lm.score)
    ctx.chosen = {lm.object_id for lm in ranked[: ctx.cfg.max_landmarks + 2]}
    return _render(ctx, _OBJECT, p_first=0.2, p_more=0.5)


def _render(ctx: RenderContext, table: dict[str, Renderer], p_first: float, p_more: float) -> str:
    """Narrate the plan's steps with one renderer per step kind and join them into sentences."""
    steps = plan_steps(ctx.facts)
    ctx.must_move = all(s.kind in ("walk", "pass", "stop") for s in steps)
    skip = absorbed_steps(ctx, steps, p_first, p_more)
    clauses: list[Clause] = []
    for i, step in enumerate(steps):
        clause = None if i in skip else table[step.kind](ctx, step)
        if clause is not None and not (clause.tag == "walk" and clauses and clauses[-1].tag == "walk"):
            clauses.append(clause)  # (two plain walks in a row, a dropped bend between: say one)
    return join_clauses(clauses, ctx.rng)


def _exit(ctx: RenderContext, step: Step) -> Clause:
    """Leaving the start room: "walk out of the bedroom", "exit the bedroom through the red door"."""
    ch = step.change
    assert ch is not None  # exit steps always carry their change
    room, verb_prep = ctx.room(ch.from_room), pick_phrase(ctx.rng, EXIT_PHRASES)
    rest = f"{verb_prep[1]} the {room}".strip()
    if ch.move in ctx.door_form:
        rest += f" through {counted_door(ctx, ch)}"
    elif ch.door_style not in (None, "plain") and not ctx.drop():
        rest += f" through the {door_noun(ctx, ch.door_style)}"
    to = ctx.room(ch.to_room)
    if to != "stairs" and (chance(ctx.rng, 0.35) or (ch is ctx.facts.changes[-1] and chance(ctx.rng, 0.7))):
        rest += f" into the {to}"
        mark_goal(ctx, ch)
    return Clause(verb_prep[0], rest)


def _enter(ctx: RenderContext, step: Step) -> Clause | None:
    """Entering a room: "go through the door into the kitchen", "take the second door on your left"."""
    ch = step.change
    assert ch is not None  # enter steps always carry their change
    last, room = ch is ctx.facts.changes[-1], ctx.room(ch.to_room)
    if ch.move in ctx.door_form:
        verb, rest = pick_phrase(ctx.rng, _DOOR_VERBS)
        rest = f"{rest} {counted_door(ctx, ch)}".strip()
        if last or chance(ctx.rng, 0.6):
            rest += f" {into_room(room)}"
            mark_goal(ctx, ch)
        return Clause(verb, rest)
    if not last and ctx.drop():
        return None
    mark_goal(ctx, ch)
    if room == "stairs":
        return Clause(pick(ctx.rng, ("walk", "go", "head")), "to the stairs")
    verb, prep = pick_phrase(ctx.rng, ENTER_PHRASES)
    styled = ch.door_style not in (None, "plain")
    if ch.door_id is None or not chance(ctx.rng, 0.9 if styled else 0.4):
        return Clause(verb, f"{prep} the {room}".strip())
    door = door_noun(ctx, ch.door_style)
    if not prep:
        return Clause(verb, f"the {room} through the {door}")
    return Clause(verb, f"through the {door} {prep} the {room}")


def _turn(ctx: RenderContext, step: Step) -> Clause | None:
    """A turn: "turn right", "make a left at the door", "bear left"."""
    turn = step.turn
    assert turn is not None  # turn steps always carry their turn
    if turn.direction.startswith("slightly") and ctx.drop(0.4):
        return None  # annotators leave out most small bends
    verb, rest = pick_phrase(ctx.rng, TURN_PHRASES[turn.direction])
    vp = ctx.ix.viewpoint(ctx.facts.path[turn.at])
    anchor = ctx.facts.anchors[turn.at]
    if vp.at_door is not None and chance(ctx.rng, 0.3):
        rest += " at the door"
    elif anchor is not None and anchor not in ctx.mentioned and chance(ctx.rng, 0.2):
        rest += f" at {object_phrase(ctx, anchor)}"
    return Clause(verb, rest)


def _walk(ctx: RenderContext, step: Step) -> Clause | None:
    """A straight leg: past the chosen landmarks on it, or (sometimes) just "walk down the hallway"."""
    marks = _fresh(ctx, step.landmarks, most=2)
    room = ctx.room_of_move(step.moves[0])
    dist = sum(ctx.facts.moves[k].distance for k in step.moves)
    if marks:
        return _walk_past(ctx, marks, room, dist)
    if ctx.drop(0.5 if _leads_out(ctx, step) else 0.2) and not ctx.must_move:
        return None
    verb = pick(ctx.rng, MOVE_VERBS)
    shapes = [pick_phrase(ctx.rng, STRAIGHT_PHRASES), (verb, f"forward {metres(dist)}")]
    if room == "hallway" or dist >= 2.5:
        shapes.append((verb, f"{pick(ctx.rng, ROOM_WALK_PREPS.get(room, OTHER_ROOM_PREPS))} the {room}"))
    return Clause(*pick_phrase(ctx.rng, shapes), tag="walk")


def _leads_out(ctx: RenderContext, step: Step) -> bool:
    """Whether a walk ends where the path leaves the room (an exit or enter clause says it anyway)."""
    return ctx.facts.change_on(step.moves[-1] + 1) is not None


def _walk_past(ctx: RenderContext, marks: Sequence[Landmark], room: str, dist: float) -> Clause:
    """Walking past landmarks: "walk down the hallway past the green plant", "pass the sofa"."""
    names = and_join([object_phrase(ctx, lm.object_id) for lm in marks])
    ahead = all(lm.side == "ahead" for lm in marks)
    prep = pick(ctx.rng, TOWARD_PREPS if ahead else PASS_PREPS)
    verb = pick(ctx.rng, MOVE_VERBS)
    shapes = [(verb, f"{prep} {names}"), (verb, f"straight {prep} {names}")]
    if not ahead:
        shapes.append(("pass", names))
    if room == "hallway" or dist >= 3.0:
        where = pick(ctx.rng, ROOM_WALK_PREPS.get(room, OTHER_ROOM_PREPS))
        shapes.append((verb, f"{where} the {room} {prep} {names}"))
    if len(marks) == 1 and not ahead:
        shapes.append((verb, f"forward with {names} on your {marks[0].side}"))
    return Clause(*pick_phrase(ctx.rng, shapes))


def _pass(ctx: RenderContext, step: Step) -> Clause | None:
    """Landmarks passed while crossing into a room or on stairs."""
    marks = _fresh(ctx, step.landmarks, most=2)
    return _walk_past(ctx, marks, "", 0.0) if marks else None


def _fresh(ctx: RenderContext, marks: Sequence[Landmark], most: int) -> list[Landmark]:
    """The chosen, not yet named landmarks of a step: the `most` most distinctive, in path order."""
    fresh = [lm for lm in marks if lm.object_id in ctx.chosen and lm.object_id not in ctx.mentioned]
    keep = {lm.object_id for lm in sorted(fresh, key=lambda lm: -lm.score)[:most]}
    return [lm for lm in fresh if lm.object_id in keep]


def _stairs(ctx: RenderContext, step: Step) -> Clause:
    """Stairs: "go up the stairs", "head downstairs to the first level"."""
    st = step.stairs
    assert st is not None  # stairs steps always carry their flight
    verb, rest = pick_phrase(ctx.rng, STAIRS_PHRASES[st.direction])
    if chance(ctx.rng, 0.4):
        rest += f" to the {ordinal(st.to_storey + 1)} {pick(ctx.rng, ('level', 'floor'))}"
    return Clause(verb, rest)


def stop_clause(ctx: RenderContext, always_object: bool = False) -> Clause:
    """The stop: "stop in front of the kitchen sink", "wait by the door in the kitchen"."""
    st, room = ctx.facts.stop, ctx.facts.stop.room
    if st.object_id is not None and (st.anchor == "object" or always_object):
        relation = st.relation if st.relation in ("in front of", "next to") else "near"
        where = f"{pick(ctx.rng, RELATION_WORDS[relation])} {object_phrase(ctx, st.object_id)}"
    elif st.anchor == "door":
        where = f"{pick(ctx.rng, RELATION_WORDS['by'])} the {door_noun(ctx, st.door_style)}"
    else:
        where = in_room(room) if room == "stairs" else f"{pick(ctx.rng, ('in', 'inside'))} the {room}"
        ctx.goal_named = True
    if not ctx.goal_named:
        where = pick(ctx.rng, (f"{where} {in_room(room)}", f"{in_room(room)} {where}"))
    verb = pick(ctx.rng, (*STOP_VERBS, "come"))
    return Clause(verb, f"to a stop {where}" if verb == "come" else where)


def _stop(ctx: RenderContext, step: Step) -> Clause:
    """The final clause of an R2R-like instruction."""
    return stop_clause(ctx)


def _object_exit(ctx: RenderContext, step: Step) -> Clause:
    """Leaving the start room by the object at its door: "exit the bedroom through the door by the plant"."""
    ch = step.change
    assert ch is not None  # exit steps always carry their change
    if ch.door_object is None or ch.move in ctx.door_form or ch.door_object in ctx.mentioned:
        return _exit(ctx, step)
    verb, prep = pick_phrase(ctx.rng, EXIT_PHRASES)
    near = pick(ctx.rng, ("by", "next to", "near"))
    rest = f"{prep} the {ctx.room(ch.from_room)} through the door {near} {object_phrase(ctx, ch.door_object)}"
    return Clause(verb, rest.strip())


def _object_enter(ctx: RenderContext, step: Step) -> Clause | None:
    """Entering a room by an object: through the door by one, or into the room that holds one."""
    ch = step.change
    assert ch is not None  # enter steps always carry their change
    room = ctx.room(ch.to_room)
    inside = ctx.facts.anchors[ch.move + 1]
    if ch.move in ctx.door_form or room == "stairs":
        return _enter(ctx, step)
    mark_goal(ctx, ch)
    verb = pick(ctx.rng, ("go", "walk", "step", "head"))
    if ch.door_object is not None and ch.door_object not in ctx.mentioned and chance(ctx.rng, 0.6):
        near = pick(ctx.rng, ("by", "next to", "near"))
        return Clause(verb, f"through the door {near} {object_phrase(ctx, ch.door_object)} into the {room}")
    if inside is not None and inside not in ctx.mentioned and inside != ctx.facts.stop.object_id:
        return Clause("enter", f"the {room} with {object_phrase(ctx, inside)}")
    return _enter(ctx, step)


def _object_turn(ctx: RenderContext, step: Step) -> Clause | None:
    """A turn at the object where it happens: "turn right at the wooden table"."""
    turn = step.turn
    assert turn is not None  # turn steps always carry their turn
    if turn.direction.startswith("slightly") and ctx.drop(0.4):
        return None
    verb, rest = pick_phrase(ctx.rng, TURN_PHRASES[turn.direction])
    anchor = ctx.facts.anchors[turn.at]
    if anchor is not None and anchor != ctx.facts.stop.object_id and anchor not in ctx.mentioned:
        link = pick(ctx.rng, ("at", "when you reach", "next to", "by"))
        return Clause(verb, f"{rest} {link} {object_phrase(ctx, anchor)}")
    if ctx.ix.viewpoint(ctx.facts.path[turn.at]).at_door is not None:
        return Clause(verb, f"{rest} at the door")
    return Clause(verb, rest)


def _object_walk(ctx: RenderContext, step: Step) -> Clause | None:
    """A straight leg toward the object at its end, or past the landmarks on it."""
    if _fresh(ctx, step.landmarks, most=2):
        return _walk(ctx, step)
    start, end = step.moves[0], step.moves[-1] + 1
    verb = pick(ctx.rng, MOVE_VERBS)
    toward = ctx.facts.anchors[end]
    if toward is not None and toward != ctx.facts.stop.object_id and _approach(ctx, toward, start, end) > 0:
        return Clause(verb, f"{pick(ctx.rng, TOWARD_PREPS)} {object_phrase(ctx, toward)}")
    away = ctx.facts.anchors[start]
    if away is not None and away != ctx.facts.stop.object_id and _approach(ctx, away, start, end) < 0:
        return Clause(verb, f"away from {object_phrase(ctx, away)}")
    return _walk(ctx, step)


def _approach(ctx: RenderContext, object_id: int, start: int, end: int) -> int:
    """+1 when walking path[start..end] clearly nears an unnamed object, -1 when it clearly leaves it."""
    if object_id in ctx.mentioned:
        return 0
    a, b = (ctx.ix.viewpoint(ctx.facts.path[p]) for p in (start, end))
    gain = ctx.ix.distance(object_id, a.x, a.y) - ctx.ix.distance(object_id, b.x, b.y)
    walked = sum(m.distance for m in ctx.facts.moves[start:end])
    return 1 if gain > 0.5 * walked else (-1 if gain < -0.5 * walked else 0)


def _object_stop(ctx: RenderContext, step: Step) -> Clause:
    """The stop, always by its object when there is one."""
    return stop_clause(ctx, always_object=True)


_R2R: dict[str, Renderer] = {
    "exit": _exit, "enter": _enter, "turn": _turn, "walk": _walk, "pass": _pass, "stairs": _stairs,
    "stop": _stop,
}
_OBJECT: dict[str, Renderer] = {
    "exit": _object_exit, "enter": _object_enter, "turn": _object_turn, "walk": _object_walk,
    "pass": _pass, "stairs": _stairs, "stop": _object_stop,
}
