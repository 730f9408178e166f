"""LLM test fixtures: the real local server (SmolLM2 via xllamacpp), a scripted stub server, a tiny world."""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from vlnkit.llm.client import LLMCallError
from vlnkit.llm.server import LocalServer, smollm2_path
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.worlds.build import build_world
from vlnkit.worlds.config import WorldConfig

TINY_WORLD = WorldConfig(
    houses=4,
    seed=3,
    paths_per_house=6,
    features=False,
    generator=GeneratorConfig(num_rooms=(3, 4), back_row_prob=0.0),
)


def schema_answer(schema: dict[str, Any], pick: int = 0) -> Any:
    """A value that follows ``schema`` (the ``pick``-th enum value where there is one): a stand-in LLM."""
    if "enum" in schema:
        values = schema["enum"]
        return values[min(pick, len(values) - 1)]
    kind = schema.get("type")
    if kind == "object":
        return {k: schema_answer(v, pick) for k, v in schema.get("properties", {}).items()}
    if kind == "array":
        n = schema.get("minItems", 1)
        return [schema_answer(schema.get("items", {}), pick) for _ in range(n)]
    return {"string": "ok", "integer": 0, "number": 0.5, "boolean": False}.get(str(kind))


class StubServer:
    """An OpenAI-compatible /v1/chat/completions on 127.0.0.1 whose answers a test scripts.

    ``reply(request) -> (status, content)`` decides each answer; ``requests`` records what came.
    """

    def __init__(self) -> None:
        self.requests: list[dict[str, Any]] = []
        self.reply: Callable[[dict[str, Any]], tuple[int, str]] = self.follow_schema
        stub = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                stub.requests.append(body)
                status, content = stub.reply(body)
                data = json.dumps(
                    {
                        "id": "x",
                        "object": "chat.completion",
                        "created": 0,
                        "model": body["model"],
                        "choices": [
                            {
                                "index": 0,
                                "finish_reason": "stop",
                                "message": {"role": "assistant", "content": content},
                            }
                        ],
                        "usage": {"prompt_tokens": 11, "completion_tokens": 7, "total_tokens": 18},
                    }
                )
                raw = data.encode() if status == 200 else b'{"error": {"message": "scripted failure"}}'
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)

            def log_message(self, *args: Any) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.base_url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    @staticmethod
    def follow_schema(body: dict[str, Any]) -> tuple[int, str]:
        """A valid answer to any request that carries a JSON schema."""
        schema = body.get("response_format", {}).get("json_schema", {}).get("schema", {"type": "object"})
        return 200, json.dumps(schema_answer(schema, pick=1))

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def stub() -> Iterator[StubServer]:
    server = StubServer()
    yield server
    server.close()


@pytest.fixture(scope="session")
def local_model() -> Path:
    """The embedded SmolLM2-135M GGUF.

    Without it the tests that need it skip, saying how to install it; with
    ``VLNKIT_REQUIRE_LLM=1`` (set by ``.ci/run``, which installs it) they fail instead.
    """
    try:
        return smollm2_path()
    except LLMCallError as err:
        if os.environ.get("VLNKIT_REQUIRE_LLM") == "1":
            raise
        pytest.skip(f"the local LLM server's model is missing: {err}")


@pytest.fixture(scope="session")
def llm_server(local_model: Path) -> Iterator[LocalServer]:
    """SmolLM2-135M served by xllamacpp on 127.0.0.1 for the session (stopped after)."""
    with LocalServer() as server:
        yield server


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("llm_world")
    build_world(TINY_WORLD, out, progress=False, log=lambda _: None)
    return out
