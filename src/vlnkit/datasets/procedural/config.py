"""The configuration of the procedural instruction generator, validated on construction."""

from __future__ import annotations

from dataclasses import dataclass

from vlnkit.errors import ConfigError

# Instruction styles: R2R-like step by step, REVERIE-like goal only, every step on an object,
# and long RxR-like descriptions with what lies on either side.
STYLES = ("r2r", "goal", "object", "rxr")


@dataclass(frozen=True)
class InstructionConfig:
    """How instructions are generated from a path (lengths in metres, angles in degrees)."""

    style: str = "r2r"  # default style of InstructionGenerator.describe, one of STYLES
    paraphrases: int = 3  # default number of instructions per path (R2R has 3)
    landmark_radius: float = 1.5  # objects this close to the path, in a room it crosses, are landmarks
    anchor_radius: float = 2.5  # objects this close to a viewpoint anchor a step there ("at the bed")
    stop_radius: float = 3.0  # the stop object is the most salient one this close to the goal
    door_count_radius: float = 2.5  # doors this close beside the path count for "the second door"
    max_landmarks: int = 2  # landmarks named in one R2R-style instruction, at most
    detail_dropout: float = 0.3  # probability of leaving out an optional detail
    straight_angle: float = 20.0  # a turn under this is "go straight"
    slight_angle: float = 60.0  # under this (and over straight_angle): "turn slightly left/right"
    around_angle: float = 135.0  # over this: "turn around"
    max_attempts: int = 20  # tries per paraphrase to find one that differs from the others

    def __post_init__(self) -> None:
        if self.style not in STYLES:
            raise ConfigError(
                f"InstructionConfig.style: expected one of {', '.join(STYLES)}, got {self.style!r}"
            )
        for name in ("paraphrases", "max_attempts"):
            _check_int(name, getattr(self, name), low=1)
        _check_int("max_landmarks", self.max_landmarks, low=0)
        for name in ("landmark_radius", "anchor_radius", "stop_radius", "door_count_radius"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value > 0:
                raise ConfigError(f"InstructionConfig.{name}: expected metres > 0, got {value!r}")
        if not isinstance(self.detail_dropout, (int, float)) or not 0 <= self.detail_dropout < 1:
            raise ConfigError(
                "InstructionConfig.detail_dropout: expected a probability in [0, 1), "
                f"got {self.detail_dropout!r}"
            )
        angles = (self.straight_angle, self.slight_angle, self.around_angle)
        numeric = all(isinstance(a, (int, float)) for a in angles)
        if not numeric or not 0 < angles[0] < angles[1] < angles[2] < 180:
            raise ConfigError(
                "InstructionConfig.straight_angle/slight_angle/around_angle: expected "
                f"0 < straight < slight < around < 180 degrees, got {angles}"
            )


def check_style(style: str) -> str:
    """The style itself when known; otherwise a ConfigError listing the known ones."""
    if style not in STYLES:
        raise ConfigError(f"style: expected one of {', '.join(STYLES)}, got {style!r}")
    return style


def _check_int(name: str, value: object, low: int) -> None:
    """Raise a ConfigError unless value is an int >= low."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"InstructionConfig.{name}: expected an integer >= {low}, got {value!r}")
