"""VIM-Net's entity abstraction on hand-written instructions: numbering, resets, edge cases."""

from __future__ import annotations

from vlnkit.agents.vimnet.entities import abstract_instruction, landmark_kind, split_instruction


def test_rooms_objects_and_directions_are_numbered_in_order_of_mention() -> None:
    (sub,) = abstract_instruction("Walk from the kitchen to the sofa")
    assert sub.abstract == "walk from X1 to Y1"
    assert sub.landmarks == ("kitchen", "sofa") and sub.kinds == ("room", "object")
    (sub,) = abstract_instruction("walk past the sofa and the chair near the bedroom, "
                                  "keep left of the hallway")
    assert sub.abstract == "walk D1 Y1 and Y2 near X1 , keep D2 of X2"
    assert sub.landmarks == ("sofa", "chair", "bedroom", "hallway")
    assert sub.directions == ("past", "left")


def test_numbering_restarts_in_every_sub_instruction() -> None:
    subs = abstract_instruction("Walk past the sofa and the chair. "
                                "Then turn left at the kitchen and stop at the table.")
    assert [s.abstract for s in subs] == ["walk D1 Y1 and Y2", "turn D1 at X1", "stop at Y1"]
    assert [s.landmarks for s in subs] == [("sofa", "chair"), ("kitchen",), ("table",)]


def test_given_sub_instructions_are_used_instead_of_the_splitter() -> None:
    text = "exit the bedroom cross the room to the left and stop near the door"
    given = ("exit the bedroom", "cross the room to the left", "and stop near the door")
    subs = abstract_instruction(text, sub_instructions=given)
    assert [s.abstract for s in subs] == ["exit X1", "cross X1 to the D1", "and stop near Y1"]
    assert len(abstract_instruction(text)) == 2  # the splitter cuts at "and" before the verb "stop" only


def test_splitter_cuts_at_sentences_then_and_before_a_verb() -> None:
    assert split_instruction("Go up the stairs. Turn right, then wait by the bed and the lamp and stop") == [
        "go up the stairs", "turn right", "wait by the bed and the lamp", "stop"]


def test_glove_neighbours_of_listed_words_count_and_can_be_switched_off() -> None:
    assert landmark_kind("sofa") == "object" and landmark_kind("kitchen") == "room"
    assert landmark_kind("sofas") == "object"  # not listed: GloVe-near 'sofa'/'couch'
    assert landmark_kind("sofas", glove_threshold=1.0) is None
    assert landmark_kind("banana") is None and landmark_kind("front") is None


def test_no_entity_only_directions_and_empty_instructions() -> None:
    (sub,) = abstract_instruction("wait here")
    assert sub.landmarks == () and sub.directions == () and sub.abstract == "wait here"
    subs = abstract_instruction("turn left then go straight")
    assert [s.directions for s in subs] == [("left",), ("straight",)]
    assert all(s.landmarks == () for s in subs)
    assert [s.abstract for s in subs] == ["turn D1", "go D1"]
    (empty,) = abstract_instruction("")
    assert empty.landmarks == () and empty.directions == () and empty.abstract == ""
