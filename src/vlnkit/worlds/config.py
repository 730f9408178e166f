"""The settings of a procedural world build (``vlnkit world build``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from vlnkit.errors import ConfigError
from vlnkit.scenes.procedural.generator import GeneratorConfig

WORLD_VERSION = 1  # bump when the build's outputs change for the same config


@dataclass(frozen=True)
class WorldConfig:
    """What to build: how many houses, how they split, how many episodes, what to render."""

    houses: int = 20  # number of houses generated
    seed: int = 0  # master seed; house i gets its own seed derived from it
    unseen_fraction: float = 0.2  # houses held out of training for val_unseen
    test_fraction: float = 0.1  # houses held out for the test split (start viewpoint only)
    paths_per_house: int = 12  # R2R-style reference paths sampled per house
    val_seen_fraction: float = 0.15  # share of a training house's paths kept for val_seen
    instructions_per_path: int = 3  # paraphrases per path (R2R has 3)
    min_edges: int = 4  # R2R paths have 4-7 edges ...
    max_edges: int = 7
    min_length: float = 5.0  # ... and are 5-20 m long
    max_length: float = 20.0
    features: bool = True  # render the 36 views of every viewpoint and encode them
    feature_size: tuple[int, int] = (128, 96)  # (width, height) of the rendered views (features, boxes)
    bbox_size: tuple[int, int] = (640, 480)  # boxes are reported in MatterSim's view size
    continuous: bool = True  # write R2R-CE (VLN-CE) episodes with oracle ground truth
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)

    def __post_init__(self) -> None:
        _positive_int("houses", self.houses)
        _positive_int("paths_per_house", self.paths_per_house)
        _positive_int("instructions_per_path", self.instructions_per_path)
        _positive_int("min_edges", self.min_edges)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"WorldConfig.seed: expected an integer >= 0, got {self.seed!r}")
        for name in ("unseen_fraction", "test_fraction", "val_seen_fraction"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
                raise ConfigError(f"WorldConfig.{name}: expected a fraction in [0, 1), got {value!r}")
        if self.max_edges < self.min_edges:
            raise ConfigError(f"WorldConfig.max_edges: expected >= min_edges ({self.min_edges}), "
                              f"got {self.max_edges!r}")
        if not 0 < self.min_length <= self.max_length:
            raise ConfigError(f"WorldConfig.min_length/max_length: expected 0 < min <= max, got "
                              f"{self.min_length!r}, {self.max_length!r}")
        for name, (lo_w, lo_h) in (("feature_size", (64, 48)), ("bbox_size", (16, 16))):
            w, h = getattr(self, name)
            if not (isinstance(w, int) and isinstance(h, int) and w >= lo_w and h >= lo_h):
                raise ConfigError(f"WorldConfig.{name}: expected (width, height) of at least "
                                  f"({lo_w}, {lo_h}) pixels, got {(w, h)!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings (written into world.json)."""
        return asdict(self)


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"WorldConfig.{name}: expected a positive integer, got {value!r}")
