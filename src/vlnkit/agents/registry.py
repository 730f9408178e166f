"""Every agent by name, learned or not: a plain dict of :class:`AgentSpec` keyed by the agent's own name.

An agent is named once: a learned agent by its config's ``name`` (which its ``config.json``
records), a baseline by its class's ``name``; the registry key is read from there. The
built-in agents are listed lazily (``"module:Class"``) in :data:`BUILTIN_AGENTS` and loaded on
the first lookup. ``make_policy(name, config)`` builds a learned model;
``config_from_dict(data, expected=...)`` rebuilds a checkpoint's config from its
``config.json`` and refuses a checkpoint of another agent. Third parties register an agent
with :func:`register`, or with an entry point in the ``vlnkit.agents`` group whose object is
an :class:`AgentSpec` or a ``(config class, model class)`` pair (a learned agent).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, NoReturn

from torch import nn

from vlnkit.config import ConfigBase
from vlnkit.errors import ConfigError, UnknownNameError

ENTRY_POINT_GROUP = "vlnkit.agents"

# (config class, agent class) of each built-in agent; a baseline has no config.
BUILTIN_AGENTS: tuple[tuple[str | None, str], ...] = (
    ("vlnkit.agents.seq2seq.configuration_seq2seq:Seq2SeqConfig",
     "vlnkit.agents.seq2seq.modeling_seq2seq:Seq2Seq"),
    ("vlnkit.agents.follower.configuration_follower:FollowerConfig",
     "vlnkit.agents.follower.modeling_follower:Follower"),
    ("vlnkit.agents.transformer.configuration_transformer:TransformerConfig",
     "vlnkit.agents.transformer.modeling_transformer:TransformerAgent"),
    ("vlnkit.agents.vimnet.configuration_vimnet:VimNetConfig", "vlnkit.agents.vimnet.modeling_vimnet:VimNet"),
    ("vlnkit.agents.cma.configuration_cma:CMAConfig", "vlnkit.agents.cma.modeling_cma:CMA"),
    ("vlnkit.agents.cma.configuration_cma:Seq2SeqCEConfig", "vlnkit.agents.cma.modeling_cma:Seq2SeqCE"),
    ("vlnkit.agents.speaker.configuration_speaker:SpeakerConfig",
     "vlnkit.agents.speaker.modeling_speaker:Speaker"),
    (None, "vlnkit.agents.baselines:StopAgent"),
    (None, "vlnkit.agents.baselines:ShortestAgent"),
    (None, "vlnkit.agents.baselines:RandomAgent"),
)


@dataclass(frozen=True)
class AgentSpec:
    """A registered agent: its name, class, config class (None for a baseline) and whether it learns."""

    name: str
    agent: type  # a learned model (an nn.Module built from its config) or a baseline Agent class
    config: type[ConfigBase] | None = None
    learned: bool = True

    @classmethod
    def of(cls, agent: type, config: type[ConfigBase] | None = None) -> AgentSpec:
        """The spec of an agent class: learned when it has a config (named by it), else named by the class."""
        if config is None:
            return cls(str(getattr(agent, "name", "")) or _unnamed(agent), agent, None, learned=False)
        own = getattr(agent, "name", config.name)
        if own != config.name:
            raise ConfigError(f"agent {agent.__name__}: its name {own!r} differs from its config's "
                              f"{config.name!r} (an agent is named once, by its config)")
        return cls(config.name or _unnamed(config), agent, config, learned=True)


AGENTS: dict[str, AgentSpec] = {}  # filled with BUILTIN_AGENTS on the first lookup
_builtins_loaded = False


def _unnamed(cls: type) -> NoReturn:
    """Refuse an agent class without a name."""
    raise ConfigError(f"{cls.__name__}: expected a class attribute 'name' (the agent's registry name)")


def _load(entry: str) -> type:
    """The class a ``"module:Class"`` entry names (imported on first use)."""
    module, _, attr = entry.partition(":")
    found: type = getattr(importlib.import_module(module), attr)
    return found


def _agents() -> dict[str, AgentSpec]:
    """AGENTS with the built-in agents loaded (on the first call; names registered before are kept)."""
    global _builtins_loaded
    if not _builtins_loaded:
        _builtins_loaded = True
        for config, agent in BUILTIN_AGENTS:
            spec = AgentSpec.of(_load(agent), None if config is None else _load(config))
            AGENTS.setdefault(spec.name, spec)
    return AGENTS


def register(agent: type, config: type[ConfigBase] | None = None) -> AgentSpec:
    """Add (or replace) an agent under its own name: a learned model with its config, or a baseline."""
    spec = AgentSpec.of(agent, config)
    _agents()[spec.name] = spec
    return spec


def _plugins() -> dict[str, Any]:
    """Entry points of the ``vlnkit.agents`` group by name."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def known_agents(learned: bool | None = None) -> list[str]:
    """Registered agent names (built-ins and entry points), sorted; ``learned`` filters learned/baselines."""
    names = sorted({*_agents(), *_plugins()})
    return names if learned is None else [n for n in names if agent_spec(n).learned == learned]


def agent_spec(name: str) -> AgentSpec:
    """The spec of a registered agent; an unknown name lists the known ones."""
    agents = _agents()
    if name not in agents:
        plugins = _plugins()
        if name not in plugins:
            raise UnknownNameError("agent", name, known_agents())
        loaded = plugins[name].load()
        spec = loaded if isinstance(loaded, AgentSpec) else AgentSpec.of(loaded[1], loaded[0])
        if spec.name != name:
            raise ConfigError(f"entry point {name!r} of group {ENTRY_POINT_GROUP}: its agent is named "
                              f"{spec.name!r} (name the entry point after the agent)")
        agents[name] = spec
    return agents[name]


def agent_classes(name: str) -> tuple[type[ConfigBase], type[nn.Module]]:
    """(config class, model class) of a registered learned agent."""
    spec = agent_spec(name)
    if spec.config is None:
        raise ConfigError(f"agent {name!r} is a baseline: it has no config or model to build "
                          f"(learned agents: {', '.join(known_agents(learned=True))})")
    return spec.config, spec.agent


def config_class(name: str) -> type[ConfigBase]:
    """The config class of a registered learned agent."""
    return agent_classes(name)[0]


def config_from_dict(data: Any, expected: str | None = None) -> ConfigBase:
    """A config from ``to_dict`` output (its ``name`` picks the class); ``expected`` must match it."""
    if not isinstance(data, dict) or not isinstance(data.get("name"), str):
        raise ConfigError("agent config: expected an object with the agent's 'name', got "
                          f"{type(data).__name__} {str(data)[:80]!r}")
    if expected is not None and data["name"] != expected:
        raise ConfigError(f"agent config: this is a {data['name']!r} config, not {expected!r} "
                          "(a checkpoint of another agent?)")
    return config_class(data["name"]).from_dict(data)


def make_policy(name: str, config: ConfigBase | dict[str, Any] | None = None) -> nn.Module:
    """Build learned agent ``name`` from its config (an instance, a ``to_dict`` dict, or None = defaults)."""
    config_cls, model_cls = agent_classes(name)
    if config is None:
        config = config_cls()
    elif isinstance(config, dict):
        config = config_from_dict(config, expected=name)
    if not isinstance(config, config_cls):
        raise ConfigError(f"make_policy({name!r}): expected a {config_cls.__name__}, "
                          f"got a {type(config).__name__}")
    model: nn.Module = model_cls(config)
    return model
