"""ReThinkNav-style zero-shot LLM navigator: waypoints, scene text, contextual reasoning, loop recovery.

Liu et al., "ReThinkNav: Zero-Shot Vision-and-Language Navigation with Open-Source LLMs via
Contextual Reasoning and Loop Recovery". Runs against any OpenAI-compatible server through
:mod:`vlnkit.llm`; see :func:`run_continuous` and :func:`run_discrete`.
"""

from vlnkit.agents.llm_navigator.configuration_llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.modeling_llm_navigator import LLMNavigator
from vlnkit.agents.llm_navigator.run import NavigatorRun, run_continuous, run_discrete

__all__ = ["LLMNavigator", "LLMNavigatorConfig", "NavigatorRun", "run_continuous", "run_discrete"]
