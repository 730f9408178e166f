"""Model configs (validation, JSON round trip) and the registry of learned agents."""

from __future__ import annotations

import json
from typing import ClassVar

import pytest
import torch
from torch import nn

from vlnkit.agents.baselines import BASELINES, RandomAgent
from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.follower import Follower, FollowerConfig
from vlnkit.agents.registry import (
    AGENTS,
    AgentSpec,
    agent_classes,
    agent_spec,
    config_from_dict,
    known_agents,
    make_policy,
    register,
)
from vlnkit.agents.seq2seq import Seq2Seq, Seq2SeqConfig
from vlnkit.agents.speaker import Speaker, SpeakerConfig
from vlnkit.agents.text import TextConfig
from vlnkit.errors import ConfigError, UnknownNameError

TEXT = TextConfig(vocabulary=("walk", "left", "stop"))
CONFIGS = [Seq2SeqConfig, FollowerConfig, SpeakerConfig]


@pytest.mark.parametrize("cls", CONFIGS)
def test_config_json_round_trip_records_the_name(cls: type) -> None:
    config = cls(text=TEXT, features=FeatureConfig(use_objects=True, angle_repeat=4), hidden_size=64)
    data = json.loads(json.dumps(config.to_dict()))
    assert data["name"] == cls.name and data["text"]["vocabulary"] == ["walk", "left", "stop"]
    assert cls.from_dict(data) == config
    assert config_from_dict(data) == config


@pytest.mark.parametrize("cls", CONFIGS)
@pytest.mark.parametrize(("field", "value", "expected"), [
    ("hidden_size", 0, "an integer >= 1"),
    ("hidden_size", -4, "an integer >= 1"),
    ("hidden_size", 2.5, "an integer"),
    ("hidden_size", True, "an integer"),
    ("dropout", 1.0, r"a number in \[0, 1\)"),
    ("dropout", -0.1, r"a number in \[0, 1\)"),
    ("dropout", "0.5", "a number"),
    ("features", {"use_images": True}, "a FeatureConfig"),
])
def test_out_of_range_values_are_refused_naming_field_expected_and_got(cls: type, field: str, value: object,
                                                                       expected: str) -> None:
    with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field}: expected {expected}, got {value!r}"):
        cls(**{field: value})


def test_model_specific_checks() -> None:
    with pytest.raises(ConfigError, match=r"FollowerConfig\.hidden_size: expected an even integer"):
        FollowerConfig(hidden_size=33)
    with pytest.raises(ConfigError, match=r"FollowerConfig\.feature_dropout"):
        FollowerConfig(feature_dropout=1.5)
    with pytest.raises(ConfigError, match=r"FollowerConfig\.future_steps: expected an integer >= 0"):
        FollowerConfig(future_steps=-1)
    with pytest.raises(ConfigError, match=r"Seq2SeqConfig\.action_embedding_size"):
        Seq2SeqConfig(action_embedding_size=0)


def test_from_dict_refuses_unknown_keys_and_other_models() -> None:
    data = Seq2SeqConfig(text=TEXT).to_dict()
    with pytest.raises(ConfigError, match=r"unknown field\(s\) \['hiden_size'\]"):
        Seq2SeqConfig.from_dict({**data, "hiden_size": 3})
    with pytest.raises(ConfigError, match="config is for model 'seq2seq', not 'follower'"):
        FollowerConfig.from_dict(data)
    with pytest.raises(ConfigError, match="a 'seq2seq' config, not 'follower'"):
        config_from_dict(data, expected="follower")
    with pytest.raises(ConfigError, match=r"FeatureConfig: unknown field\(s\) \['colour'\]"):
        Seq2SeqConfig.from_dict({**data, "features": {"colour": 1}})


def test_registry_builds_each_agent_from_a_config_or_its_dict() -> None:
    assert {"seq2seq", "follower", "speaker"} <= set(known_agents())
    for name, model_cls, config in [("seq2seq", Seq2Seq, Seq2SeqConfig(text=TEXT, hidden_size=16)),
                                    ("follower", Follower, FollowerConfig(text=TEXT, hidden_size=16)),
                                    ("speaker", Speaker, SpeakerConfig(text=TEXT, hidden_size=16))]:
        torch.manual_seed(0)
        model = make_policy(name, config)
        torch.manual_seed(0)
        again = make_policy(name, config.to_dict())
        assert type(model) is model_cls and model.name == name and again.config == config
        assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), again.state_dict().values(),
                                                     strict=True))
    with pytest.raises(ConfigError, match="expected a FollowerConfig, got a Seq2SeqConfig"):
        make_policy("follower", Seq2SeqConfig(text=TEXT))
    with pytest.raises(ConfigError, match=r"text\.vocabulary: expected the training split's words"):
        make_policy("follower")


def test_unknown_agent_lists_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match=r"unknown agent 'folower'; known: .*follower.*seq2seq.*"
                                               r"\(did you mean 'follower'\?\)"):
        make_policy("folower")


def test_register_names_an_agent_once_by_its_config() -> None:
    class TinyConfig(SpeakerConfig):
        name: ClassVar[str] = "tiny"

    class Tiny(nn.Module):
        name = TinyConfig.name

        def __init__(self, config: TinyConfig) -> None:
            super().__init__()
            self.config = config

    class Misnamed(Tiny):
        name = "other"

    spec = register(Tiny, TinyConfig)
    try:
        assert spec == AgentSpec("tiny", Tiny, TinyConfig, learned=True) and AGENTS["tiny"] is spec
        assert agent_classes("tiny") == (TinyConfig, Tiny) and "tiny" in known_agents(learned=True)
        assert isinstance(make_policy("tiny", TinyConfig()), Tiny)
        with pytest.raises(ConfigError, match="its name 'other' differs from its config's 'tiny'"):
            register(Misnamed, TinyConfig)
    finally:
        AGENTS.pop("tiny", None)


def test_baselines_sit_beside_the_learned_agents() -> None:
    assert known_agents(learned=False) == ["random", "shortest", "stop"]
    assert {"follower", "seq2seq", "speaker"} <= set(known_agents(learned=True))
    assert agent_spec("random") == AgentSpec("random", RandomAgent, None, learned=False)
    assert agent_spec("follower").config is FollowerConfig and agent_spec("follower").agent is Follower
    assert [agent_spec(n).agent.name for n in known_agents()] == known_agents()  # the key is the name
    assert tuple(sorted(BASELINES)) == tuple(known_agents(learned=False))
    with pytest.raises(ConfigError, match="'stop' is a baseline"):
        make_policy("stop")



def test_loading_every_agent_leaves_the_global_rng_alone() -> None:
    """Importing the agent modules draws no random numbers: seeded runs in one process stay identical.

    (A module-level ``nn.Module`` built at import once shifted torch's RNG by the first lookup only,
    so the first run of a process differed from every later one.) In a fresh process, since the
    modules of this one are already imported.
    """
    import subprocess
    import sys

    code = ("import torch; torch.manual_seed(0); want = torch.rand(4); torch.manual_seed(0); "
            "from vlnkit.agents.registry import known_agents; known_agents(); "
            "got = torch.rand(4); print(bool(torch.equal(want, got)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True", out.stderr
