"""One OpenAI-compatible chat client: timeout, retries left to the caller, cache, replay, failures as values.

Built on the ``openai`` package (rather than raw ``httpx``): every target server - Ollama,
vLLM, llama.cpp, xllamacpp, hosted APIs - speaks its API, and it parses usage and
``response_format`` for us; the SDK's own retries are switched off (``max_retries=0``) so
that each attempt is ours, counted and written to the ledger. A server that refuses a JSON
schema (HTTP 400) is asked again, and from then on, in plain JSON mode. A request that fails (server
down, timeout, HTTP error) is returned as a :class:`Completion` with ``error`` set, never
raised: an episode must not crash on its LLM. In replay mode the server is never contacted;
a request missing from the cache comes back with an error, and the caller falls back.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from vlnkit.errors import LLMCallError
from vlnkit.llm.cache import ResponseCache, request_key
from vlnkit.llm.config import LLMConfig

Messages = Sequence[Mapping[str, str]]


@dataclass(frozen=True)
class Completion:
    """One request's outcome: the answer text, its tokens and latency, or the error that replaced it."""

    text: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0  # measured now: 0 for an answer read back from the cache
    finish_reason: str | None = None
    error: str | None = None  # "timeout", "connection", "http 500", "replay miss", ...
    cached: bool = False

    def record(self) -> dict[str, Any]:
        """The fields a cache line stores."""
        out = asdict(self)
        out.pop("cached")
        return out


def response_format(mode: str, schema: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The ``response_format`` to send: a strict JSON schema, plain JSON mode, or none."""
    if schema is None or mode == "none":
        return None
    if mode == "json_object":
        return {"type": "json_object"}
    return {"type": "json_schema", "json_schema": {"name": "answer", "strict": True, "schema": dict(schema)}}


def _error_name(exc: Exception) -> str:
    """A short, stable name of a failed request (what the ledger records)."""
    import openai

    if isinstance(exc, openai.APITimeoutError):
        return "timeout"
    if isinstance(exc, openai.APIConnectionError):
        return "connection"
    if isinstance(exc, openai.APIStatusError):
        return f"http {exc.status_code}"
    return type(exc).__name__


class ChatClient:
    """Chat completions against ``config.base_url``, through an optional :class:`ResponseCache`."""

    def __init__(
        self, config: LLMConfig, cache: ResponseCache | None = None, *, replay: bool = False
    ) -> None:
        if replay and cache is None:
            raise LLMCallError("ChatClient: replay needs a cache to read the answers from")
        self.config = config
        self.cache = cache
        self.replay = replay
        self.server_calls = 0  # requests actually sent (tests check replay sends none)
        self.schema_refused = False  # the server answered HTTP 400 to a JSON schema: JSON mode from then on
        self._lock = threading.Lock()
        self._sdk: Any = None

    def _client(self) -> Any:
        if self._sdk is None:
            try:
                import openai
            except ImportError as exc:
                raise LLMCallError(
                    "calling an LLM server needs the openai package: pip install 'vlnkit[llm]'"
                ) from exc
            self._sdk = openai.OpenAI(
                base_url=self.config.base_url,
                api_key=self.config.api_key,
                timeout=self.config.timeout_s,
                max_retries=0,
            )
        return self._sdk

    def params(
        self, schema: Mapping[str, Any] | None, attempt: int, max_tokens: int | None = None
    ) -> dict[str, Any]:
        """The sampling parameters of one attempt (part of the cache key)."""
        c = self.config
        out: dict[str, Any] = {
            "temperature": c.temperature,
            "seed": c.seed + attempt,
            "max_tokens": c.max_tokens if max_tokens is None else max_tokens,
        }
        fmt = response_format("json_object" if self.schema_refused else c.structured, schema)
        if fmt is not None:
            out["response_format"] = fmt
        return out

    def complete(
        self,
        messages: Messages,
        schema: Mapping[str, Any] | None = None,
        attempt: int = 0,
        max_tokens: int | None = None,
    ) -> Completion:
        """One chat completion: from the cache when it holds the request, else from the server."""
        params = self.params(schema, attempt, max_tokens)
        key = request_key(self.config.model, messages, params)
        hit = self.cache.get(key) if self.cache is not None else None
        if hit is not None and (self.replay or hit.get("error") is None):
            done = Completion(text=hit.get("text") or "", prompt_tokens=int(hit.get("prompt_tokens") or 0),
                              completion_tokens=int(hit.get("completion_tokens") or 0),
                              finish_reason=hit.get("finish_reason"), error=hit.get("error"), cached=True)
        elif self.replay:
            return Completion(text="", error="replay miss")
        else:
            done = self._call(messages, params)
            if self.cache is not None:
                self.cache.put(key, self.config.model, done.record())
        if done.error == "http 400" and params.get("response_format", {}).get("type") == "json_schema":
            self.schema_refused = True  # e.g. a server without schemas: plain JSON mode from now on
            return self.complete(messages, schema, attempt, max_tokens)
        return done

    def _call(self, messages: Messages, params: Mapping[str, Any]) -> Completion:
        sdk = self._client()
        with self._lock:
            self.server_calls += 1
        start = time.perf_counter()
        try:
            reply = sdk.chat.completions.create(model=self.config.model, messages=list(messages), **params)
        except Exception as exc:  # any failure of the request is a value: the caller falls back
            return Completion(text="", latency_s=time.perf_counter() - start, error=_error_name(exc))
        latency = time.perf_counter() - start
        choice = reply.choices[0] if reply.choices else None
        usage = reply.usage
        return Completion(
            text=(choice.message.content or "") if choice is not None else "",
            prompt_tokens=int(getattr(usage, "prompt_tokens", 0) or 0),
            completion_tokens=int(getattr(usage, "completion_tokens", 0) or 0),
            latency_s=latency,
            finish_reason=None if choice is None else choice.finish_reason,
        )
