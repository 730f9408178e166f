"""JSON answers: strict parse, repair of near misses, schema checks (no server)."""

from __future__ import annotations

import pytest

from vlnkit.llm.structured import parse_answer, repair_json, schema_errors

SCHEMA = {
    "type": "object",
    "properties": {"choice": {"type": "integer", "enum": [0, 1, 2]}, "reason": {"type": "string"}},
    "required": ["choice", "reason"],
    "additionalProperties": False,
}


def test_valid_answer_parses_without_repair() -> None:
    assert parse_answer('{"choice": 2, "reason": "kitchen"}', SCHEMA) == (
        {"choice": 2, "reason": "kitchen"},
        False,
        None,
    )


@pytest.mark.parametrize(
    "text",
    [
        '```json\n{"choice": 1, "reason": "door"}\n```',  # code fence
        'Sure! {"choice": 1, "reason": "door",} hope that helps',  # prose and a trailing comma
        "{'choice': 1, 'reason': 'door'}",  # single quotes
        '{"choice": "1", "reason": "door"}',  # an integer written as a string
        '{"choice": 1, "reason": "do',  # cut off at max_tokens
    ],
)
def test_near_misses_are_repaired(text: str) -> None:
    value, repaired, error = parse_answer(text, SCHEMA)
    assert error is None and repaired
    assert value["choice"] == 1 and value["reason"].startswith("do")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", "empty answer"),
        ("   ", "empty answer"),
        ("I would go left.", "malformed JSON"),
        ('{"choice": 7, "reason": "x"}', "schema"),
        ('{"reason": "x"}', "schema"),
    ],
)
def test_unusable_answers_name_the_problem(text: str, expected: str) -> None:
    value, _, error = parse_answer(text, SCHEMA)
    assert value is None and error is not None and error.startswith(expected)


def test_schema_errors_name_the_field() -> None:
    errors = schema_errors({"choice": True, "reason": 3}, SCHEMA)
    assert any("$.choice" in e for e in errors) and any("$.reason" in e for e in errors)


def test_repair_refuses_text_without_an_object() -> None:
    with pytest.raises(ValueError, match="no JSON object"):
        repair_json("left, then right")


def test_llm_call_error_is_a_named_vlnkit_error_importable_from_both_places() -> None:
    from vlnkit import errors
    from vlnkit.llm import LLMCallError
    from vlnkit.llm.client import LLMCallError as from_client

    assert LLMCallError is from_client is errors.LLMCallError
    assert issubclass(LLMCallError, errors.VlnkitError)
