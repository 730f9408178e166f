"""Generated instructions for paths through hand-built procedural houses: grounded, correct, varied.

The house (plan view, y up, heading clockwise from +y; viewpoints are numbered)::

    y=10 +-------------------+---------+
         | living room       | kitchen |
         |  [blue sofa]      | [sink]  |
         |          7        |    6    |
         |                   |[table]  |
    y=6  +--------D3---------+--D1(5)--+
         | hallway 2  [plant] 3   [painting]  4  |
    y=4  +--D0(1)--+---------+--D2-----+
         | bedroom |         |bathroom |
         |    0    |         | [mirror]|
         | [bed]   |         |    8    |
    y=0  +---------+         +---------+
        x=0       4         6         10

The bedroom -> kitchen path 0-1-2-3-4-5-6 turns right in the hallway, walks past the green
plant (right) and the wall painting (left), turns left into the second door on its left and
stops in front of the kitchen sink. The bathroom's mirror is within 1.5 m of the hallway path
but behind a wall, and the blue sofa is far from it: neither may be mentioned.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from vlnkit.datasets.procedural import (
    STYLES,
    InstructionConfig,
    InstructionGenerator,
    describe_path_facts,
)
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.scenes.procedural.house import ROOM_TYPES, Door, House, HouseObject, Room, Viewpoint

GRAY = (0.5, 0.5, 0.5)
KITCHEN_PATH = [0, 1, 2, 3, 4, 5, 6]
RIGHT_PATH = [0, 1, 2, 3]  # out of the bedroom, right along the hallway
LEFT_PATH = [8, 4, 3]  # out of the bathroom, left along the hallway


def room(room_id: int, kind: str, x0: float, y0: float, x1: float, y1: float, storey: int = 0) -> Room:
    return Room(room_id, kind, storey, x0, y0, x1, y1, GRAY, "plain", GRAY, "plain")


def obj(
    object_id: int, category: str, name: str, center: tuple[float, float, float],
    size: tuple[float, float, float], room_id: int, on_floor: bool = True,
) -> HouseObject:
    return HouseObject(
        object_id, category, name, "box", center, size, GRAY, "plain", room_id, on_floor=on_floor
    )


def vp(i: int, x: float, y: float, room_id: int, at_door: int | None = None, z: float = 1.5) -> Viewpoint:
    return Viewpoint(f"vp{i:02d}", x, y, z, room_id, at_door)


def make_house() -> House:
    """The one-storey, five-room house drawn in the module docstring."""
    rooms = (
        room(0, "hallway", 0, 4, 10, 6), room(1, "bedroom", 0, 0, 4, 4), room(2, "kitchen", 6, 6, 10, 10),
        room(3, "bathroom", 6, 0, 10, 4), room(4, "living room", 0, 6, 6, 10),
    )
    doors = (
        Door(0, 2.0, 4.0, 0, "x", 0.9, (1, 0)), Door(1, 8.0, 6.0, 0, "x", 0.9, (0, 2)),
        Door(2, 8.0, 4.0, 0, "x", 0.9, (0, 3)), Door(3, 4.5, 6.0, 0, "x", 0.9, (0, 4)),
    )
    objects = (
        obj(0, "bed", "double bed", (1.0, 1.0, 0.0), (1.6, 2.0, 0.6), 1),
        obj(1, "lighting", "white lamp", (3.5, 0.5, 0.0), (0.3, 0.3, 1.5), 1),
        obj(2, "plant", "green plant", (5.0, 4.35, 0.0), (0.4, 0.4, 1.0), 0),
        obj(3, "picture", "wall painting", (6.5, 5.95, 1.2), (1.0, 0.05, 0.7), 0, on_floor=False),
        obj(4, "mirror", "large mirror", (7.0, 3.9, 1.0), (0.8, 0.05, 1.0), 3, on_floor=False),
        obj(5, "sink", "kitchen sink", (8.0, 9.7, 0.0), (1.0, 0.6, 0.9), 2),
        obj(6, "table", "wooden table", (6.7, 7.2, 0.0), (0.8, 0.8, 0.75), 2),
        obj(7, "sofa", "blue sofa", (2.0, 9.0, 0.0), (2.0, 0.9, 0.8), 4),
        obj(8, "toilet", "white toilet", (9.0, 1.0, 0.0), (0.5, 0.7, 0.8), 3),
        obj(9, "cushion", "orange cushion", (2.0, 9.0, 0.8), (0.4, 0.4, 0.2), 4),
        obj(10, "sink", "bathroom sink", (9.6, 3.0, 0.0), (0.6, 0.5, 0.9), 3),
    )
    viewpoints = (
        vp(0, 2, 2, 1), vp(1, 2, 4, 1, at_door=0), vp(2, 2, 5, 0), vp(3, 5, 5, 0), vp(4, 8, 5, 0),
        vp(5, 8, 6, 2, at_door=1), vp(6, 8, 8.5, 2), vp(7, 4.5, 8, 4), vp(8, 8, 2, 3),
    )
    edges = ((0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (3, 7), (4, 8))
    return House("toyhouse", 0, 1, rooms, (), doors, objects, viewpoints, edges, (0, 0, 10, 10))


def make_two_storey_house() -> House:
    """A living room and stairs below; a landing and a bedroom above."""
    rooms = (
        room(0, "living room", 0, 0, 4, 4), room(1, "stairs", 4, 0, 6, 4),
        room(2, "bedroom", 0, 0, 4, 4, storey=1), room(3, "hallway", 4, 0, 6, 4, storey=1),
    )
    doors = (Door(0, 4.0, 1.0, 0, "y", 0.9, (0, 1)), Door(1, 4.0, 3.0, 1, "y", 0.9, (3, 2), "red arched"))
    objects = (
        obj(0, "tv_monitor", "black television", (0.5, 2.0, 0.8), (0.2, 1.2, 0.7), 0),
        obj(1, "bed", "single bed", (1.5, 2.0, 3.0), (1.0, 2.0, 0.6), 2),
        obj(2, "cushion", "yellow cushion", (1.5, 1.5, 3.6), (0.4, 0.4, 0.2), 2),
    )
    viewpoints = (
        vp(0, 2, 1, 0), vp(1, 5, 1, 1), vp(2, 5, 2, 1, z=3.0), vp(3, 5, 3, 3, z=4.5), vp(4, 2, 3, 2, z=4.5),
    )
    edges = ((0, 1), (1, 2), (2, 3), (3, 4))
    return House("twostorey", 0, 2, rooms, (), doors, objects, viewpoints, edges, (0, 0, 6, 4))


@pytest.fixture(scope="module")
def house() -> House:
    return make_house()


@pytest.fixture(scope="module")
def gen() -> InstructionGenerator:
    return InstructionGenerator()


def many(gen: InstructionGenerator, house: House, path: list[int], style: str, seeds: int = 20) -> list[str]:
    """Instructions for one path over several seeds."""
    return [t for s in range(seeds) for t in gen.describe(house, path, np.random.default_rng(s), style=style)]


# --- facts ---------------------------------------------------------------------------------------


def test_facts_of_the_kitchen_path(house: House) -> None:
    facts = describe_path_facts(house, KITCHEN_PATH)
    assert [s.room for s in facts.segments] == ["bedroom", "hallway", "kitchen"]
    bends = {t.at: t.direction for t in facts.turns if t.direction != "straight"}
    assert bends == {2: "right", 4: "left"}
    assert [(c.from_room, c.to_room, c.door_id) for c in facts.changes] == [(1, 0, 0), (0, 2, 1)]
    kitchen_door = facts.changes[1]
    assert (kitchen_door.door_side, kitchen_door.door_ordinal, kitchen_door.approach) == ("left", 2, 4)
    sides = {lm.name: lm.side for lm in facts.landmarks}
    assert sides == {"green plant": "right", "wall painting": "left", "wooden table": "left"}
    stop = facts.stop
    assert (stop.room, stop.object_name, stop.relation) == ("kitchen", "kitchen sink", "in front of")
    assert stop.object_id == 5
    assert facts.length == pytest.approx(2 + 1 + 6 + 1 + 2.5)


def test_turn_classes_and_start_heading(house: House) -> None:
    facts = describe_path_facts(house, RIGHT_PATH, start_heading=np.pi)  # facing south, the path goes north
    assert facts.turns[0].at == 0 and facts.turns[0].direction == "around"
    cfg = InstructionConfig()
    from vlnkit.datasets.procedural.facts import classify_turn

    degrees = {
        10: "straight", 40: "slightly right", -40: "slightly left", 90: "right", -90: "left", 170: "around",
    }
    for deg, word in degrees.items():
        assert classify_turn(np.radians(deg), cfg) == word


def test_stairs_facts() -> None:
    house = make_two_storey_house()
    up = describe_path_facts(house, [0, 1, 2, 3, 4])
    assert [(s.direction, s.storeys, s.to_storey) for s in up.stairs] == [("up", 1, 1)]
    down = describe_path_facts(house, [4, 3, 2, 1, 0])
    assert [(s.direction, s.to_storey) for s in down.stairs] == [("down", 0)]


def test_bad_paths_are_named_errors(house: House) -> None:
    with pytest.raises(DataFormatError, match="no edge between viewpoints 0 and 2"):
        describe_path_facts(house, [0, 2])
    with pytest.raises(DataFormatError, match=r"not in 0\.\.8"):
        describe_path_facts(house, [0, 99])
    with pytest.raises(DataFormatError, match="at least 2"):
        describe_path_facts(house, [0])


# --- R2R style -----------------------------------------------------------------------------------


def test_mentions_start_and_goal_rooms(gen: InstructionGenerator, house: House) -> None:
    for text in many(gen, house, KITCHEN_PATH, "r2r"):
        assert "bedroom" in text and "kitchen" in text, text


def test_turn_directions(gen: InstructionGenerator, house: House) -> None:
    verbs = "turn|turning|make|making|take|taking|go|going|bear|bearing|veer|veering"
    turn_words = rf"\b({verbs}) (to the |a )?{{}}\b"
    for text in many(gen, house, RIGHT_PATH, "r2r"):
        assert re.search(turn_words.format("right"), text, re.I), text
        assert "left" not in text, text
    for text in many(gen, house, LEFT_PATH, "r2r"):
        assert re.search(turn_words.format("left"), text, re.I), text
        assert not re.search(turn_words.format("right"), text, re.I), text


def test_landmarks_near_are_named_and_far_or_hidden_are_not(gen: InstructionGenerator, house: House) -> None:
    texts = many(gen, house, KITCHEN_PATH, "r2r") + many(gen, house, KITCHEN_PATH, "rxr", seeds=5)
    joined = " ".join(texts)
    assert "green plant" in joined and "wall painting" in joined
    for hidden in ("mirror", "sofa", "toilet", "lamp", "cushion", "bathroom sink", "living room"):
        assert hidden not in joined, hidden


def test_stop_point(gen: InstructionGenerator, house: House) -> None:
    for text in many(gen, house, KITCHEN_PATH, "r2r"):
        assert "kitchen sink" in text or "the sink" in text, text
        assert re.search(r"\b(stop|wait|stand|come to a stop)\b", text, re.I), text


def test_counted_door(gen: InstructionGenerator, house: House) -> None:
    texts = many(gen, house, KITCHEN_PATH, "r2r")
    assert any(re.search(r"second door on (your|the) left", t) for t in texts)


def test_paraphrases_differ_and_are_deterministic(gen: InstructionGenerator, house: House) -> None:
    for style in STYLES:
        a = gen.describe(house, KITCHEN_PATH, np.random.default_rng(7), style=style)
        b = gen.describe(house, KITCHEN_PATH, np.random.default_rng(7), style=style)
        assert a == b and len(a) == 3 and len(set(a)) == 3, (style, a)
        assert a != gen.describe(house, KITCHEN_PATH, np.random.default_rng(8), style=style)
    assert len(gen.describe(house, KITCHEN_PATH, np.random.default_rng(0), n=5)) == 5


def test_stairs_are_said(gen: InstructionGenerator) -> None:
    house = make_two_storey_house()
    up_words = re.compile(r"up the stairs|upstairs|climb(ing)? the stairs|stairs up", re.I)
    for text in many(gen, house, [0, 1, 2, 3, 4], "r2r"):
        assert up_words.search(text), text
        assert "living room" in text and "bedroom" in text, text
    down_words = re.compile(r"down the stairs|downstairs|descend(ing)? the stairs|stairs down", re.I)
    for text in many(gen, house, [4, 3, 2, 1, 0], "r2r"):
        assert down_words.search(text), text


# --- other styles --------------------------------------------------------------------------------


def test_goal_instruction_names_a_goal_room_object(gen: InstructionGenerator, house: House) -> None:
    kitchen = {o.object_id: o.name for o in house.objects if o.room_id == 2}
    for seed in range(20):
        text, target = gen.goal_instruction(house, KITCHEN_PATH, np.random.default_rng(seed))
        assert target == 5 and kitchen[target] in text and "kitchen" in text, text
        assert "bedroom" not in text and "hallway" not in text, text


def test_goal_instruction_levels_and_relations() -> None:
    gen = InstructionGenerator()
    house = make_two_storey_house()
    texts = [gen.goal_instruction(house, [0, 1, 2, 3, 4], np.random.default_rng(s))[0] for s in range(30)]
    assert all(re.search(r"second (level|floor)|level 2|upstairs", t) for t in texts), texts
    assert all("single bed" in t or "cushion" in t for t in texts), texts


def test_goal_instruction_without_objects_is_a_named_error() -> None:
    house = make_house()
    objects = tuple(o for o in house.objects if o.room_id != 4)
    bare = House(house.scan, 0, 1, house.rooms, (), house.doors, objects, house.viewpoints, house.edges)
    with pytest.raises(DataFormatError, match="holds no object"):
        InstructionGenerator().goal_instruction(bare, [0, 1, 2, 3, 7], np.random.default_rng(0))


def test_a_house_without_objects_still_gets_directions() -> None:
    house = make_house()
    empty = House(house.scan, 0, 1, house.rooms, (), house.doors, (), house.viewpoints, house.edges)
    gen = InstructionGenerator()
    facts = gen.facts(empty, KITCHEN_PATH)
    assert facts.landmarks == () and facts.stop.anchor == "room" and facts.stop.object_id is None
    for style in ("r2r", "object", "rxr"):
        for text in gen.describe(empty, KITCHEN_PATH, np.random.default_rng(0), style=style):
            assert "bedroom" in text and "kitchen" in text and "right" in text and "left" in text, text


def test_object_style_anchors_steps_on_objects(gen: InstructionGenerator, house: House) -> None:
    for text in many(gen, house, KITCHEN_PATH, "object"):
        mentioned = set(re.findall(r"\b(bed|plant|painting|table|sink)\b", text))
        assert len(mentioned) >= 4, text


def test_rxr_is_longer_and_says_sides(gen: InstructionGenerator, house: House) -> None:
    r2r = many(gen, house, KITCHEN_PATH, "r2r", seeds=10)
    rxr = many(gen, house, KITCHEN_PATH, "rxr", seeds=10)
    assert np.mean([len(t.split()) for t in rxr]) > 1.8 * np.mean([len(t.split()) for t in r2r])
    for text in rxr:
        assert text.count(".") >= 5, text
        assert re.search(r"green plant (on|to) your right", text), text
        assert re.search(r"wall painting (on|to) your left", text), text


# --- grammar, grounding, variety -----------------------------------------------------------------


@pytest.mark.parametrize("style", STYLES)
def test_grammar(gen: InstructionGenerator, house: House, style: str) -> None:
    paths = [KITCHEN_PATH, RIGHT_PATH, LEFT_PATH, [6, 5, 4, 3, 7], [7, 3, 4, 8]]
    for path in paths:
        for text in many(gen, house, path, style, seeds=10):
            assert text.endswith(".") and "  " not in text and " ," not in text and ".." not in text, text
            for sent in re.split(r"(?<=\.) ", text):
                assert sent[0].isupper() and sent.endswith("."), (sent, text)
            for article, word in re.findall(r"\b(a|an) (\w+)(?!-)", text, flags=re.I):  # not "a U-turn"
                vowel = word[0].lower() in "aeiou"
                assert (article.lower() == "an") == vowel, text


def test_rooms_named_are_the_house_rooms(gen: InstructionGenerator, house: House) -> None:
    absent = [k for k in ROOM_TYPES if k not in {r.kind for r in house.rooms}]
    paths = (KITCHEN_PATH, LEFT_PATH, [6, 5, 4, 3, 7])
    texts = [t for p in paths for s in STYLES for t in many(gen, house, p, s, seeds=5)]
    for text in texts:
        for kind in absent:
            assert not re.search(rf"\b{kind}\b", text), (kind, text)


def test_vocabulary_is_varied(gen: InstructionGenerator, house: House) -> None:
    paths = [KITCHEN_PATH, RIGHT_PATH, LEFT_PATH, [6, 5, 4, 3, 7], [7, 3, 4, 8], [8, 4, 5, 6]]
    r2r = [t for p in paths for t in many(gen, house, p, "r2r", seeds=30)]
    words = {w for t in r2r for w in re.findall(r"[a-z]+", t.lower())}
    assert len(words) >= 85, sorted(words)
    everything = {
        w for p in paths for s in STYLES for t in many(gen, house, p, s, seeds=10)
        for w in re.findall(r"[a-z]+", t.lower())
    }
    assert len(everything) >= 140, len(everything)
    synonyms = (
        "walk", "go", "head", "proceed", "move", "exit", "leave", "past", "by", "alongside", "wait", "stand",
    )
    for word in synonyms:
        assert word in words, word


# --- config --------------------------------------------------------------------------------------


def test_config_errors_name_the_field(gen: InstructionGenerator, house: House) -> None:
    with pytest.raises(ConfigError, match=r"style: expected one of r2r, goal, object, rxr, got 'poem'"):
        InstructionConfig(style="poem")
    with pytest.raises(ConfigError, match=r"style.*'poem'"):
        gen.describe(house, KITCHEN_PATH, np.random.default_rng(0), style="poem")
    with pytest.raises(ConfigError, match="landmark_radius"):
        InstructionConfig(landmark_radius=0)
    with pytest.raises(ConfigError, match="detail_dropout"):
        InstructionConfig(detail_dropout=1.5)
    with pytest.raises(ConfigError, match="straight_angle"):
        InstructionConfig(straight_angle=90)
    with pytest.raises(ConfigError, match="paraphrases"):
        InstructionConfig(paraphrases=0)
    with pytest.raises(ConfigError, match="n: expected"):
        gen.describe(house, KITCHEN_PATH, np.random.default_rng(0), n=0)


def test_config_changes_output(house: House) -> None:
    wide = InstructionGenerator(InstructionConfig(landmark_radius=3.0))
    names = {lm.name for lm in wide.facts(house, KITCHEN_PATH).landmarks}
    assert "large mirror" not in names and {"green plant", "wall painting"} <= names
    gen = InstructionGenerator(InstructionConfig(style="rxr", paraphrases=2))
    texts = gen.describe(house, KITCHEN_PATH, np.random.default_rng(0))
    assert len(texts) == 2 and all("on your" in t for t in texts)
