"""On the real local server (SmolLM2-135M, xllamacpp): structured answers, timeout, killed server, replay."""

from __future__ import annotations

import json
from pathlib import Path

from vlnkit.agents.llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.evaluate import evaluate
from vlnkit.llm import ChatClient, LLMConfig, ask_json
from vlnkit.llm.server import LocalServer

SCHEMA = {
    "type": "object",
    "properties": {"choice": {"type": "integer", "enum": [1, 2, 3]}},
    "required": ["choice"],
    "additionalProperties": False,
}
NAV = LLMNavigatorConfig(max_steps=1, view_features="histogram")


def _llm(url: str, **kw: object) -> LLMConfig:
    return LLMConfig(base_url=url, timeout_s=120.0, retries=0, max_tokens=48, **kw)  # type: ignore[arg-type]


def test_the_server_gives_schema_valid_json(llm_server: LocalServer) -> None:
    answer = ask_json(
        ChatClient(_llm(llm_server.base_url)), [{"role": "user", "content": "Choose 1, 2 or 3."}], SCHEMA
    )
    assert answer.path == "parsed" and answer.value["choice"] in (1, 2, 3)
    assert answer.prompt_tokens > 0 and answer.completion_tokens > 0 and answer.latency_s > 0


def test_a_timeout_is_recorded_and_the_evaluation_finishes(
    llm_server: LocalServer, tiny_world: Path, tmp_path: Path
) -> None:
    llm = LLMConfig(base_url=llm_server.base_url, timeout_s=0.001, retries=1)
    summary = evaluate(tiny_world, tmp_path, llm, NAV, limit=1, progress=False)
    episode = json.loads((tmp_path / "episodes.json").read_text())[0]
    assert summary["paths"]["fallback"] == summary["decisions"] and "timeout" in episode["failures"]


def test_a_killed_server_is_recorded_per_episode(local_model: Path, tiny_world: Path, tmp_path: Path,
                                                  monkeypatch) -> None:
    server = LocalServer().start()
    real = ChatClient._call

    def call_then_kill(self: ChatClient, messages, params):  # the server dies after its first answer
        out = real(self, messages, params)
        server.kill()
        return out

    monkeypatch.setattr(ChatClient, "_call", call_then_kill)
    try:
        summary = evaluate(tiny_world, tmp_path, _llm(server.base_url), NAV, limit=2, progress=False)
    finally:
        server.stop()
    episodes = json.loads((tmp_path / "episodes.json").read_text())
    assert summary["episodes"] == 2 and not server.alive()
    assert all("connection" in e["failures"] for e in episodes)  # each episode records the failure
    assert len(json.loads((tmp_path / "submission.json").read_text())) == 2


def test_replay_gives_the_same_trajectories_without_a_server(local_model: Path, tiny_world: Path,
                                                            tmp_path: Path) -> None:
    with LocalServer() as server:
        first = evaluate(tiny_world, tmp_path / "o", _llm(server.base_url), NAV, limit=1, progress=False)
    assert first["server_calls"] > 0 and not server.alive()
    again = evaluate(
        tiny_world,
        tmp_path / "r",
        _llm(server.base_url),
        NAV,
        limit=1,
        replay=True,
        cache_from=tmp_path / "o",
        progress=False,
    )
    assert again["server_calls"] == 0 and again["paths"] == first["paths"]
    assert (tmp_path / "r" / "submission.json").read_bytes() == (
        tmp_path / "o" / "submission.json"
    ).read_bytes()
