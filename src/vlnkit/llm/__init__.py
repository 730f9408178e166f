"""Layer 5: one OpenAI-compatible chat client, prompt templates, a response cache, a ledger, a local server.

No navigation logic lives here: :mod:`vlnkit.agents.llm_navigator` builds the prompts and reads
the answers. Everything needs the ``llm`` extra (``pip install 'vlnkit[llm]'``) only when a
server is actually called; replaying from a cache needs no server and no ``openai`` import.
"""

from vlnkit.llm.cache import ResponseCache
from vlnkit.llm.client import ChatClient, Completion, LLMCallError
from vlnkit.llm.config import LLMConfig
from vlnkit.llm.ledger import Ledger
from vlnkit.llm.prompts import load_template
from vlnkit.llm.structured import StructuredAnswer, ask_json

__all__ = [
    "ChatClient",
    "Completion",
    "LLMCallError",
    "LLMConfig",
    "Ledger",
    "ResponseCache",
    "StructuredAnswer",
    "ask_json",
    "load_template",
]
