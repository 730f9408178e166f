"""Settings of an OpenAI-compatible chat backend (Ollama, vLLM, llama.cpp, xllamacpp, a hosted API)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vlnkit.config import ConfigBase, option

DEFAULT_MODEL = "smollm2-135m"  # the alias `vlnkit llm serve` gives the embedded SmolLM2-135M-Instruct
STRUCTURED_MODES = ("json_schema", "json_object", "none")


@dataclass(frozen=True)
class LLMConfig(ConfigBase):
    """Where the server is, which model, and how each call is made."""

    name: ClassVar[str] = "llm"
    base_url: str = option("http://127.0.0.1:8080/v1", help="OpenAI-compatible base URL (ends in /v1).")
    model: str = option(DEFAULT_MODEL, help="Model name the server knows (Ollama: e.g. qwen3:32b).")
    api_key: str = option("none", help="API key; local servers ignore it.")
    timeout_s: float = option(60.0, help="Seconds before one request is abandoned.")
    retries: int = option(2, help="Extra attempts after a failed or unparsable answer.")
    temperature: float = option(0.0, help="Sampling temperature (0: greedy, replayable).")
    seed: int = option(0, help="Sampling seed sent with every request (attempt k sends seed + k).")
    max_tokens: int = option(256, help="Most completion tokens per answer.")
    structured: str = option(
        "json_schema",
        help="How JSON is requested: json_schema (a schema the "
        "server enforces), json_object, or none (prompt only).",
    )
    concurrency: int = option(1, help="Requests in flight at once (episodes decided in parallel).")

    def validate(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            self.fail("base_url", "an http:// or https:// URL", self.base_url)
        if not self.model:
            self.fail("model", "a model name", self.model)
        if not self.timeout_s > 0:
            self.fail("timeout_s", "a number of seconds > 0", self.timeout_s)
        if self.retries < 0:
            self.fail("retries", "an integer >= 0", self.retries)
        if not 0.0 <= self.temperature <= 2.0:
            self.fail("temperature", "a number in [0, 2]", self.temperature)
        self.check_positive("max_tokens", "concurrency")
        self.check_choice("structured", STRUCTURED_MODES)
