"""The settings of a procedural world build (``vlnkit world build``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from vlnkit.config import ConfigBase, option
from vlnkit.scenes.procedural.generator import GeneratorConfig

# Bump when the build's outputs change for the same config. 2: the R2R-CE ground truth walks each
# reference waypoint with the env's geodesic follower (was a straight line that could clip doors).
WORLD_VERSION = 2


@dataclass(frozen=True)
class WorldConfig(ConfigBase):
    """What to build: how many houses, how they split, how many episodes, what to render."""

    houses: int = option(20, help="number of houses generated")
    seed: int = option(0, help="master seed; house i gets its own seed derived from it")
    unseen_fraction: float = option(0.2, help="houses held out of training for val_unseen")
    test_fraction: float = option(0.1, help="houses held out for the test split (start viewpoint only)")
    paths_per_house: int = option(12, help="R2R-style reference paths sampled per house")
    val_seen_fraction: float = option(0.15, help="share of a training house's paths kept for val_seen")
    instructions_per_path: int = option(3, help="paraphrases per path (R2R has 3)")
    goals_per_start: int = option(1, help=(
        "K > 1: reference paths come in groups of K that share a start viewpoint and start heading and "
        "end at goals more than 2 x the 3 m success radius apart (straight line, so under any path "
        "distance); without the instruction an agent can pick the goal only by chance (1 in K). "
        "paths_per_house counts paths (a multiple of K); starts with fewer than K such goals are skipped "
        "(seeded); paths stay on their start's storey. 1: paths drawn independently (R2R, and every "
        "world built before this option)"))
    min_edges: int = option(4, help="fewest edges of a reference path (R2R paths have 4-7)")
    max_edges: int = option(7, help="most edges of a reference path")
    min_length: float = option(5.0, help="shortest reference path in metres (R2R paths are 5-20 m long)")
    max_length: float = option(20.0, help="longest reference path in metres")
    features: bool = option(True, help="render the 36 views of every viewpoint and encode them")
    feature_size: tuple[int, int] = option(
        (128, 96), help="(width, height) of the rendered views (features, boxes)")
    bbox_size: tuple[int, int] = option((640, 480), help="boxes are reported in MatterSim's view size")
    continuous: bool = option(True, help="write R2R-CE (VLN-CE) episodes with oracle ground truth")
    generator: GeneratorConfig = option(factory=GeneratorConfig, help="how each house is generated")

    def validate(self) -> None:
        for name in ("houses", "paths_per_house", "instructions_per_path", "min_edges", "goals_per_start"):
            if getattr(self, name) < 1:
                self.fail(name, "a positive integer", getattr(self, name))
        if self.seed < 0:
            self.fail("seed", "an integer >= 0", self.seed)
        for name in ("unseen_fraction", "test_fraction", "val_seen_fraction"):
            if not 0.0 <= getattr(self, name) < 1.0:
                self.fail(name, "a fraction in [0, 1)", getattr(self, name))
        if self.max_edges < self.min_edges:
            self.fail("max_edges", f">= min_edges ({self.min_edges})", self.max_edges)
        if not 0 < self.min_length <= self.max_length:
            self.fail("min_length/max_length", "0 < min <= max", (self.min_length, self.max_length))
        for name, (lo_w, lo_h) in (("feature_size", (64, 48)), ("bbox_size", (16, 16))):
            w, h = getattr(self, name)
            if w < lo_w or h < lo_h:
                self.fail(name, f"(width, height) of at least ({lo_w}, {lo_h}) pixels", (w, h))
        if self.paths_per_house % self.goals_per_start:
            self.fail("paths_per_house", f"a multiple of goals_per_start ({self.goals_per_start})",
                      self.paths_per_house)

    def to_dict(self) -> dict[str, Any]:
        """The fields, less ``goals_per_start`` at its default: worlds built before it keep their digest."""
        out = super().to_dict()
        if self.goals_per_start == 1:
            del out["goals_per_start"]
        return out
