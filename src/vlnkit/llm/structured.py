"""Ask for JSON, parse it strictly, repair it, retry, and say which of those paths the answer took.

The path of every answer is one of ``parsed`` (valid on the first attempt as it came),
``repaired`` (valid on the first attempt after :func:`repair_json`), ``retried`` (valid on a
later attempt) or ``fallback`` (no attempt gave a valid answer; ``value`` is None and the
caller substitutes its safe choice). ``errors`` lists what went wrong on each failed attempt.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vlnkit.llm.client import ChatClient, Messages

PATHS = ("parsed", "repaired", "retried", "fallback")
_FENCE = re.compile(r"^```(?:json)?\s*|\s*```$", re.IGNORECASE)
_TRAILING_COMMA = re.compile(r",\s*([}\]])")
_TYPES: dict[str, tuple[type, ...]] = {
    "object": (dict,),
    "array": (list,),
    "string": (str,),
    "integer": (int,),
    "number": (int, float),
    "boolean": (bool,),
}


@dataclass
class StructuredAnswer:
    """A validated JSON answer (or None) and how it was obtained: path, attempts, tokens, latency."""

    value: Any
    path: str
    attempts: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    cached: int = 0  # attempts answered from the cache
    errors: list[str] = field(default_factory=list)
    text: str = ""  # the last answer's raw text


def schema_errors(value: Any, schema: Mapping[str, Any], where: str = "$") -> list[str]:
    """What in ``value`` breaks ``schema`` (the JSON-schema subset we send: types, required, enum, bounds)."""
    kind = schema.get("type")
    if kind is not None:
        ok = isinstance(value, _TYPES[kind]) and not (
            kind in ("integer", "number") and isinstance(value, bool)
        )
        if not ok:
            return [f"{where}: expected {kind}, got {type(value).__name__}"]
    out: list[str] = []
    if "enum" in schema and value not in schema["enum"]:
        out.append(f"{where}: {value!r} is not one of {list(schema['enum'])}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            out.append(f"{where}: {value} < minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            out.append(f"{where}: {value} > maximum {schema['maximum']}")
    if isinstance(value, dict):
        out += [f"{where}: missing {name!r}" for name in schema.get("required", ()) if name not in value]
        for name, sub in schema.get("properties", {}).items():
            if name in value:
                out += schema_errors(value[name], sub, f"{where}.{name}")
    if isinstance(value, list) and "items" in schema:
        for k, item in enumerate(value):
            out += schema_errors(item, schema["items"], f"{where}[{k}]")
    return out


def _close_brackets(text: str) -> str:
    """Close a truncated JSON text: an open string, then every open bracket, innermost first."""
    stack, in_string, escaped = [], False, False
    for ch in text:
        if in_string:
            escaped = ch == "\\" and not escaped
            if ch == '"' and not escaped:
                in_string = False
            continue
        if ch == '"':
            in_string = True
        elif ch in "{[":
            stack.append("}" if ch == "{" else "]")
        elif ch in "}]" and stack:
            stack.pop()
    tail = '"' if in_string else ""
    return text + tail + "".join(reversed(stack))


def repair_json(text: str) -> Any:
    """Best-effort JSON from a near miss: code fences, prose around the object, trailing commas,
    single quotes, a cut-off end. Raises ``ValueError`` when nothing parses."""
    body = _FENCE.sub("", text.strip())
    start = body.find("{")
    if start < 0:
        raise ValueError("no JSON object in the answer")
    body = body[start:]
    end = body.rfind("}")
    candidates = [body[: end + 1]] if end >= 0 else []
    candidates.append(_close_brackets(body))
    for cand in candidates:
        for variant in (cand, cand.replace("'", '"')):
            try:
                return json.loads(_TRAILING_COMMA.sub(r"\1", variant))
            except json.JSONDecodeError:
                continue
    raise ValueError("the answer is not JSON, even after repair")


def _coerce(value: Any, schema: Mapping[str, Any]) -> Any:
    """Integers written as strings or floats become integers where the schema wants them (a repair)."""
    kind = schema.get("type")
    if kind == "integer" and isinstance(value, str) and value.strip().lstrip("-").isdigit():
        return int(value.strip())
    if kind == "integer" and isinstance(value, float) and value.is_integer():
        return int(value)
    if kind == "object" and isinstance(value, dict):
        props = schema.get("properties", {})
        return {k: _coerce(v, props[k]) if k in props else v for k, v in value.items()}
    if kind == "array" and isinstance(value, list) and "items" in schema:
        return [_coerce(v, schema["items"]) for v in value]
    return value


def parse_answer(text: str, schema: Mapping[str, Any]) -> tuple[Any, bool, str | None]:
    """(value, repaired, error): the strict parse if valid, else a repaired one, else the error."""
    if not text.strip():
        return None, False, "empty answer"
    try:
        value = json.loads(text)
        errors = schema_errors(value, schema)
        if not errors:
            return value, False, None
    except json.JSONDecodeError:
        pass
    try:
        value = _coerce(repair_json(text), schema)
    except ValueError as exc:
        return None, False, f"malformed JSON: {exc}"
    errors = schema_errors(value, schema)
    if errors:
        return None, False, "schema: " + "; ".join(errors[:3])
    return value, True, None


def _retry_messages(messages: Messages, text: str, error: str) -> list[dict[str, str]]:
    """The conversation of the next attempt: the bad answer and what was wrong with it."""
    out = [dict(m) for m in messages]
    if text.strip():
        out.append({"role": "assistant", "content": text[:2000]})
    out.append(
        {
            "role": "user",
            "content": f"That answer was not usable ({error[:200]}). "
            "Reply again with one JSON object only, following the requested format.",
        }
    )
    return out


def ask_json(
    client: ChatClient,
    messages: Sequence[Mapping[str, str]],
    schema: Mapping[str, Any],
    retries: int | None = None,
    max_tokens: int | None = None,
) -> StructuredAnswer:
    """Ask until the answer is valid against ``schema``: 1 + ``retries`` attempts, then ``fallback``."""
    total = (client.config.retries if retries is None else retries) + 1
    out = StructuredAnswer(value=None, path="fallback")
    current: Messages = list(messages)
    for attempt in range(total):
        done = client.complete(current, schema, attempt, max_tokens)
        out.attempts += 1
        out.prompt_tokens += done.prompt_tokens
        out.completion_tokens += done.completion_tokens
        out.latency_s += done.latency_s
        out.cached += int(done.cached)
        out.text = done.text
        if done.error is not None:
            out.errors.append(done.error)
            if done.error in ("connection", "replay miss"):
                break  # the server is gone (or this is a replay): further attempts cannot help
            continue
        value, repaired, error = parse_answer(done.text, schema)
        if error is None:
            out.value = value
            out.path = "retried" if attempt else ("repaired" if repaired else "parsed")
            return out
        if done.finish_reason == "length":
            error += " (cut at max_tokens)"
        out.errors.append(error)
        current = _retry_messages(messages, done.text, error)
    return out
