"""The response cache: keys, persistence, torn lines; the client's cache and replay paths (stub server)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vlnkit.errors import DataFormatError
from vlnkit.llm import ChatClient, LLMConfig, ResponseCache
from vlnkit.llm.cache import request_key

MESSAGES = [{"role": "user", "content": "hello"}]


def test_key_depends_on_model_messages_and_parameters() -> None:
    base = request_key("m", MESSAGES, {"temperature": 0.0, "seed": 0})
    assert base == request_key("m", MESSAGES, {"seed": 0, "temperature": 0.0})  # order-free
    assert base != request_key("n", MESSAGES, {"temperature": 0.0, "seed": 0})
    assert base != request_key("m", [{"role": "user", "content": "hello!"}], {"temperature": 0.0, "seed": 0})
    assert base != request_key("m", MESSAGES, {"temperature": 0.0, "seed": 1})


def test_cache_survives_a_torn_last_line(tmp_path: Path) -> None:
    cache = ResponseCache(tmp_path)
    cache.put("k1", "m", {"text": "a", "prompt_tokens": 3})
    cache.put("k2", "m", {"text": "b"})
    with open(cache.path, "a") as handle:
        handle.write('{"key": "k3", "text": "c')  # a crash mid-line
    again = ResponseCache(tmp_path)
    assert len(again) == 2 and again.get("k1")["text"] == "a" and again.skipped == [3]


def test_read_only_cache_needs_a_file(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError, match="no response cache"):
        ResponseCache(tmp_path / "nothing", read_only=True)


def test_client_answers_a_repeat_from_the_cache(stub, tmp_path: Path) -> None:
    client = ChatClient(LLMConfig(base_url=stub.base_url), ResponseCache(tmp_path))
    first = client.complete(MESSAGES)
    second = client.complete(MESSAGES)
    assert not first.cached and second.cached and second.text == first.text
    assert client.server_calls == 1 and len(stub.requests) == 1
    line = json.loads(ResponseCache(tmp_path).path.read_text().splitlines()[0])
    assert line["model"] == "smollm2-135m" and line["prompt_tokens"] == 11


def test_replay_never_calls_the_server(stub, tmp_path: Path) -> None:
    ChatClient(LLMConfig(base_url=stub.base_url), ResponseCache(tmp_path)).complete(MESSAGES)
    replay = ChatClient(
        LLMConfig(base_url=stub.base_url), ResponseCache(tmp_path, read_only=True), replay=True
    )
    assert replay.complete(MESSAGES).cached
    missed = replay.complete([{"role": "user", "content": "never asked"}])
    assert missed.error == "replay miss" and replay.server_calls == 0 and len(stub.requests) == 1
