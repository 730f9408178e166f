"""The one config base (vlnkit.config): types, help text in field metadata, JSON round trip, every config."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pytest

from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.follower import FollowerConfig
from vlnkit.agents.seq2seq import Seq2SeqConfig
from vlnkit.agents.speaker import SpeakerConfig
from vlnkit.agents.text import TextConfig
from vlnkit.config import HELP_KEY, ConfigBase, field_docs, option
from vlnkit.datasets.procedural.config import InstructionConfig
from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.generator import GeneratorConfig
from vlnkit.training.agents import DataSources
from vlnkit.training.config import TrainConfig
from vlnkit.training.recipes import WorldFollowerRecipe
from vlnkit.training.speaker import SpeakerTrainConfig
from vlnkit.training.testing import TinyConfig
from vlnkit.worlds.build import config_digest
from vlnkit.worlds.config import WorldConfig

EVERY_CONFIG = [FollowerConfig, Seq2SeqConfig, SpeakerConfig, TextConfig, FeatureConfig, TinyConfig,
                TrainConfig, SpeakerTrainConfig, DataSources, WorldFollowerRecipe, WorldConfig,
                InstructionConfig]


@dataclass(frozen=True)
class Walk(ConfigBase):
    """A made-up config with every kind of field the base checks."""

    name: ClassVar[str] = "walk"
    steps: int = option(30, help="Actions per episode.")
    radius: float = option(3.0, help="Success radius in metres.")
    size: tuple[int, int] = option((64, 48), help="(width, height).")
    words: tuple[str, ...] = option((), help="Known words.")
    out: Path | None = option(None, help="Where to write.")
    generator: GeneratorConfig = option(factory=GeneratorConfig, help="A plain nested dataclass.")


@pytest.mark.parametrize("cls", EVERY_CONFIG)
def test_every_config_derives_the_base_and_documents_every_field(cls: type) -> None:
    assert issubclass(cls, ConfigBase)
    docs = field_docs(cls)
    assert set(docs) == {f.name for f in dataclasses.fields(cls)}
    assert all(docs.values()), [k for k, v in docs.items() if not v]


@pytest.mark.parametrize("cls", EVERY_CONFIG)
def test_every_config_round_trips_through_json(cls: type) -> None:
    config = cls()
    assert cls.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_help_lives_in_the_field_metadata() -> None:
    by_name = {f.name: f for f in dataclasses.fields(Walk)}
    assert by_name["steps"].metadata[HELP_KEY] == "Actions per episode."
    assert field_docs(Walk)["generator"] == "A plain nested dataclass."
    assert Walk().generator == GeneratorConfig() and Walk().generator is not Walk().generator


def test_round_trip_restores_tuples_paths_and_nested_dataclasses() -> None:
    walk = Walk(size=(80, 60), words=("left", "stop"), out=Path("runs/x"),
                generator=GeneratorConfig(num_rooms=(3, 4)))
    data = json.loads(json.dumps(walk.to_dict()))
    assert data["name"] == "walk" and data["out"] == "runs/x" and data["generator"]["num_rooms"] == [3, 4]
    assert Walk.from_dict(data) == walk


@pytest.mark.parametrize(("field", "value", "expected"), [
    ("steps", 2.5, "an integer"),
    ("steps", True, "an integer"),
    ("radius", float("nan"), "a finite number"),
    ("radius", "3", "a number"),
    ("size", (64,), r"a list of 2: \(an integer, an integer\)"),
    ("size", (64, 4.5), r"a list of 2: \(an integer, an integer\)"),
    ("words", ("a", 1), "a list of strings"),
    ("out", "runs/x", "a path or null"),
    ("generator", {"num_rooms": [3, 4]}, "a GeneratorConfig"),
])
def test_bad_values_name_the_class_the_field_what_was_expected_and_what_came(field: str, value: object,
                                                                             expected: str) -> None:
    with pytest.raises(ConfigError, match=rf"Walk\.{field}: expected {expected}, got "):
        Walk(**{field: value})  # type: ignore[arg-type]


def test_from_dict_refuses_unknown_keys_and_another_components_config() -> None:
    with pytest.raises(ConfigError, match=r"Walk: unknown field\(s\) \['stepz'\]"):
        Walk.from_dict({"stepz": 3})
    with pytest.raises(ConfigError, match="this config is for model 'run', not 'walk'"):
        Walk.from_dict({"name": "run"})


def test_world_config_serializes_as_before() -> None:
    # World bytes depend on this digest (world.json, resumable builds). Pinned from the build
    # before WorldConfig derived ConfigBase: print(config_digest(WorldConfig())) to regenerate,
    # and bump WORLD_VERSION if it must change. Re-pinned at WORLD_VERSION 2 (the digest hashes it).
    assert config_digest(WorldConfig()) == "edce1a092b12c317"
    small = WorldConfig(houses=4, seed=3, paths_per_house=6, feature_size=(64, 48),
                        generator=GeneratorConfig(num_rooms=(3, 4), back_row_prob=0.0))
    assert config_digest(small) == "77bd7cd1a250eac8"


def test_check_above_zero_names_the_field() -> None:
    @dataclass(frozen=True)
    class Step(ConfigBase):
        name: ClassVar[str] = "step"
        size: float = option(0.25, help="metres")

        def validate(self) -> None:
            self.check_above_zero("size")

    assert Step(size=1e-9).size == 1e-9
    for bad in (0.0, -1.0):
        with pytest.raises(ConfigError, match=r"Step\.size: expected a number > 0"):
            Step(size=bad)
