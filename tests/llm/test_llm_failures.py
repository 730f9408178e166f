"""Bad answers never crash an episode: malformed JSON, empty answers, HTTP errors (scripted stub server)."""

from __future__ import annotations

import json
from pathlib import Path

from vlnkit.agents.llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.evaluate import evaluate
from vlnkit.llm import ChatClient, LLMConfig, ask_json

SCHEMA = {
    "type": "object",
    "properties": {"choice": {"type": "integer", "enum": [0, 1]}},
    "required": ["choice"],
    "additionalProperties": False,
}
ASK = [{"role": "user", "content": "choose"}]


def _client(stub, retries: int = 2) -> ChatClient:
    return ChatClient(LLMConfig(base_url=stub.base_url, retries=retries))


def test_malformed_json_is_repaired_on_the_first_attempt(stub) -> None:
    stub.reply = lambda body: (200, 'Answer: {"choice": 1,}')
    answer = ask_json(_client(stub), ASK, SCHEMA)
    assert answer.path == "repaired" and answer.value == {"choice": 1} and answer.attempts == 1


def test_garbage_then_a_valid_answer_is_retried(stub) -> None:
    answers = iter(["no idea", '{"choice": 0}'])
    stub.reply = lambda body: (200, next(answers))
    answer = ask_json(_client(stub), ASK, SCHEMA)
    assert answer.path == "retried" and answer.value == {"choice": 0} and answer.attempts == 2
    assert answer.errors[0].startswith("malformed JSON")
    assert stub.requests[1]["messages"][-1]["content"].startswith("That answer was not usable")


def test_empty_answers_end_in_the_fallback(stub) -> None:
    stub.reply = lambda body: (200, "")
    answer = ask_json(_client(stub, retries=1), ASK, SCHEMA)
    assert answer.path == "fallback" and answer.value is None and answer.errors == ["empty answer"] * 2


def test_http_errors_are_recorded_not_raised(stub) -> None:
    stub.reply = lambda body: (500, "")
    answer = ask_json(_client(stub, retries=1), ASK, SCHEMA)
    assert answer.path == "fallback" and answer.errors == ["http 500", "http 500"]


def _eval(stub, world: Path, out: Path) -> dict:
    llm = LLMConfig(base_url=stub.base_url, retries=1)
    return evaluate(
        world, out, llm, LLMNavigatorConfig(max_steps=3, view_features="histogram"), limit=2, progress=False
    )


def test_an_evaluation_with_malformed_and_empty_answers_finishes(
    stub, tiny_world: Path, tmp_path: Path
) -> None:
    replies = iter(["{not json", ""] * 100)
    stub.reply = lambda body: (200, next(replies))
    summary = _eval(stub, tiny_world, tmp_path / "o")
    assert summary["episodes"] == 2 and summary["paths"]["fallback"] == summary["decisions"] > 0
    episodes = json.loads((tmp_path / "o" / "episodes.json").read_text())
    assert all(
        "empty answer" in e["failures"] and any(f.startswith("malformed") for f in e["failures"])
        for e in episodes
    )
    ledger = [json.loads(line) for line in (tmp_path / "o" / "ledger.jsonl").read_text().splitlines()]
    assert len(ledger) == summary["decisions"] and {r["path"] for r in ledger} == {"fallback"}
    assert set(json.loads((tmp_path / "o" / "submission.json").read_text())) == {
        e["instr_id"] for e in episodes
    }


def test_a_server_refusing_schemas_is_asked_in_json_mode(stub) -> None:
    def reply(body: dict) -> tuple[int, str]:
        if body.get("response_format", {}).get("type") == "json_schema":
            return 400, ""
        return 200, '{"choice": 1}'

    stub.reply = reply
    client = _client(stub)
    first = ask_json(client, ASK, SCHEMA)
    second = ask_json(client, [{"role": "user", "content": "again"}], SCHEMA)
    assert first.path == second.path == "parsed" and client.schema_refused
    kinds = [r.get("response_format", {}).get("type") for r in stub.requests]
    assert kinds == ["json_schema", "json_object", "json_object"]  # refused once, then JSON mode


def test_replay_follows_a_refused_schema(stub, tmp_path) -> None:
    from vlnkit.llm import ResponseCache

    stub.reply = lambda body: (
        (400, "") if body["response_format"]["type"] == "json_schema" else (200, '{"choice": 0}')
    )
    ask_json(ChatClient(LLMConfig(base_url=stub.base_url), ResponseCache(tmp_path)), ASK, SCHEMA)
    replay = ChatClient(
        LLMConfig(base_url=stub.base_url), ResponseCache(tmp_path, read_only=True), replay=True
    )
    answer = ask_json(replay, ASK, SCHEMA)
    assert answer.value == {"choice": 0} and replay.server_calls == 0 and len(stub.requests) == 2
