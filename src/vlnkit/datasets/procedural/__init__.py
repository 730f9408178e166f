"""Procedural datasets: instructions generated from paths through procedural houses."""

from vlnkit.datasets.procedural.config import STYLES, InstructionConfig
from vlnkit.datasets.procedural.facts import (
    Landmark,
    Move,
    PathFacts,
    RoomChange,
    Segment,
    Stairs,
    StopTarget,
    Turn,
    describe_path_facts,
)
from vlnkit.datasets.procedural.instructions import InstructionGenerator

__all__ = [
    "STYLES",
    "InstructionConfig",
    "InstructionGenerator",
    "Landmark",
    "Move",
    "PathFacts",
    "RoomChange",
    "Segment",
    "Stairs",
    "StopTarget",
    "Turn",
    "describe_path_facts",
]
