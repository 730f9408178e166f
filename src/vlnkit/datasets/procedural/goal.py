"""REVERIE-like goal instructions: the room (and level), a task, and the target object to do it on."""

from __future__ import annotations

import math

from vlnkit.datasets.procedural.plan import RenderContext
from vlnkit.datasets.procedural.templates import chance, finish, pick, sentence
from vlnkit.datasets.procedural.vocabulary import (
    GOAL_VERBS,
    action_on_it,
    actions_for,
    indefinite,
    level_phrases,
)
from vlnkit.errors import DataFormatError
from vlnkit.scenes.procedural.house import HouseObject


def goal_target(ctx: RenderContext) -> HouseObject:
    """The object a goal instruction is about: the stop object, else the most salient one in the goal room."""
    st = ctx.facts.stop
    if st.object_id is not None:
        return ctx.ix.obj(st.object_id)
    candidates = [i for i, o in enumerate(ctx.ix.objects) if o.room_id == st.room_id]
    if not candidates:
        raise DataFormatError(
            f"the goal room (room {st.room_id}, a {st.room}) holds no object to make a goal of",
            record=ctx.facts.scan, field="path",
        )
    vp = ctx.ix.viewpoint(ctx.facts.path[-1])

    def cost(i: int) -> float:
        obj = ctx.ix.objects[i]
        return math.hypot(obj.center[0] - vp.x, obj.center[1] - vp.y) - 0.8 * float(ctx.ix.salience[i])

    return ctx.ix.objects[min(candidates, key=cost)]


def render_goal(ctx: RenderContext) -> str:
    """One goal instruction: "Go to the bathroom on the first level and clean the mirror above the sink."."""
    target = goal_target(ctx)
    room, thing = _room_phrase(ctx), _target_phrase(ctx, target)
    action, verb = pick(ctx.rng, actions_for(target.category)), pick(ctx.rng, GOAL_VERBS)
    the = f"the {thing}"
    shapes = (
        f"{verb} {room} and {action} {the}",
        f"{action} {the} in {room}",
        f"in {room}, {action} {the}",
        f"please {action} {the}, which is in {room}",
        f"{verb} {room}. {action} {the}",
        f"I need you to {action} {the} in {room}",
        f"{verb} {room} and {action} {the} there",
        f"there is {indefinite(thing)} in {room}; please {action_on_it(action)}",
    )
    return finish(sentence(pick(ctx.rng, shapes)))


def _room_phrase(ctx: RenderContext) -> str:
    """The goal room, told apart from others of its kind by level or by a neighbour when needed."""
    st, house = ctx.facts.stop, ctx.ix.house
    same = [r for r in house.rooms if r.kind == st.room]
    level = pick(ctx.rng, level_phrases(st.storey, house.storeys))
    if len(same) > 1:
        if house.storeys > 1 and sum(r.storey == st.storey for r in same) == 1:
            return f"the {st.room} {level}"
        neighbour = _unique_neighbour(ctx, st.room_id)
        if neighbour is not None:
            return f"the {st.room} next to the {neighbour}"
    if house.storeys > 1 or chance(ctx.rng, 0.4):
        return f"the {st.room} {level}"
    return f"the {st.room}"


def _unique_neighbour(ctx: RenderContext, room_id: int) -> str | None:
    """The kind of a room a door joins to this one, when no other room is of that kind."""
    kinds = [r.kind for r in ctx.ix.house.rooms]
    joined = sorted(
        ctx.ix.room(other).kind
        for d in ctx.ix.house.doors if room_id in d.rooms
        for other in d.rooms if other != room_id
    )
    return next((k for k in joined if kinds.count(k) == 1), None)


def _target_phrase(ctx: RenderContext, target: HouseObject) -> str:
    """The target's name (no article), with a neighbouring object's relation when it helps or at random."""
    related = _relation_to_neighbour(ctx, target)
    if related is not None and (ctx.ix.name_counts.get(target.name, 1) > 1 or chance(ctx.rng, 0.5)):
        return f"{target.name} {related[0]} the {related[1].name}"
    return target.name


def _relation_to_neighbour(ctx: RenderContext, target: HouseObject) -> tuple[str, HouseObject] | None:
    """The nearest other object in the target's room within 1 m, and how the target sits by it."""
    best: tuple[float, HouseObject] | None = None
    for obj in ctx.ix.objects:
        if obj.room_id != target.room_id or obj.object_id == target.object_id or obj.name == target.name:
            continue
        gap = _footprint_gap(target, obj)
        if gap < 0.3 and obj.center[2] >= target.center[2] + target.size[2] - 0.05:
            continue  # it rests on the target: "the sofa under the cushion" is no way to point at a sofa
        if gap <= 1.0 and (best is None or gap < best[0]):
            best = (gap, obj)
    if best is None:
        return None
    gap, other = best
    t0, o1 = target.center[2], other.center[2] + other.size[2]
    if gap < 0.05 and abs(t0 - o1) < 0.15:
        return "on", other
    if gap < 0.3 and t0 >= o1 - 0.05:
        return "above", other
    return (pick(ctx.rng, ("next to", "beside")) if gap <= 0.6 else "near"), other


def _footprint_gap(a: HouseObject, b: HouseObject) -> float:
    """Metres between two objects' floor footprints (0 when they overlap)."""
    ax0, ay0, _, ax1, ay1, _ = a.bounds
    bx0, by0, _, bx1, by1, _ = b.bounds
    return math.hypot(max(0.0, max(ax0, bx0) - min(ax1, bx1)), max(0.0, max(ay0, by0) - min(ay1, by1)))
