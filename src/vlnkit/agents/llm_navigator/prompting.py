"""The navigator's prompts (versioned template files) and the JSON schemas its answers must follow."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vlnkit.llm.prompts import fill, load_template

PACKAGE = "vlnkit.agents.llm_navigator"
TEXT = 40  # longest free-text field of an answer (bounded, or answers get cut at max_tokens)


def _string(limit: int = TEXT) -> dict[str, Any]:
    return {"type": "string", "maxLength": limit}


def comprehension_schema(goal_directed: bool) -> dict[str, Any]:
    """Goal-directed actions with intent and stop condition plus landmarks; or a plain list of actions."""
    if not goal_directed:
        items: dict[str, Any] = _string(60)
        return {
            "type": "object",
            "properties": {"actions": {"type": "array", "items": items, "minItems": 1, "maxItems": 4}},
            "required": ["actions"],
            "additionalProperties": False,
        }
    action = {
        "type": "object",
        "properties": {"action": _string(50), "intent": _string(30), "stop_condition": _string(30)},
        "required": ["action", "intent", "stop_condition"],
        "additionalProperties": False,
    }
    landmark = {
        "type": "object",
        "properties": {"entity": _string(25), "role": _string(30)},
        "required": ["entity", "role"],
        "additionalProperties": False,
    }
    return {
        "type": "object",
        "properties": {
            "actions": {"type": "array", "items": action, "minItems": 1, "maxItems": 4},
            "landmarks": {"type": "array", "items": landmark, "maxItems": 3},
        },
        "required": ["actions", "landmarks"],
        "additionalProperties": False,
    }


def decision_schema(choices: Sequence[int], n_candidates: int, progress: bool) -> dict[str, Any]:
    """The answer of one decision: [progress fields,] confidences, a choice among ``choices``, a reason."""
    props: dict[str, Any] = {}
    required = []
    if progress:
        props["progress"] = _string()
        props["completed"] = {"type": "integer", "minimum": 0, "maximum": 4}
        props["done"] = {"type": "boolean"}
        required += ["progress", "completed", "done"]
    props["confidence"] = {
        "type": "array",
        "items": {"type": "number"},
        "minItems": n_candidates,
        "maxItems": n_candidates,
    }
    props["reason"] = _string()
    props["choice"] = {"type": "integer", "enum": list(choices)}
    required += ["confidence", "reason", "choice"]
    return {"type": "object", "properties": props, "required": required, "additionalProperties": False}


def render(version: str, name: str, **values: object) -> str:
    """Template ``name`` of prompt version ``version`` with ``values`` filled in."""
    return fill(load_template(PACKAGE, version, name), values, name=f"{version}/{name}")


def messages(version: str, user: str) -> list[dict[str, str]]:
    """The chat messages of one request: the system prompt, then ``user``."""
    return [
        {"role": "system", "content": render(version, "system").strip()},
        {"role": "user", "content": user.strip()},
    ]
