"""Settings of the ReThinkNav-style LLM navigator; each switch of the paper's ablations is a field."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vlnkit.config import ConfigBase, option

MODES = ("waypoint", "robot")
VIEW_FEATURES = ("efficientnet", "histogram", "objects")
WAYPOINT_PREDICTORS = ("geometric", "learned")


@dataclass(frozen=True)
class LLMNavigatorConfig(ConfigBase):
    """What the navigator perceives, what it asks the LLM, and when it stops."""

    name: ClassVar[str] = "llm_navigator"
    prompt_version: str = option("v1", help="Folder of prompt templates (agents/llm_navigator/prompts/V).")
    mode: str = option(
        "waypoint",
        help="waypoint: choose among predicted waypoints (or nav-graph "
        "candidates); robot: forward 0.25 m / turn left 30 / turn right 30 / done, no waypoints.",
    )
    max_steps: int = option(20, help="Most LLM decisions per episode (the paper: 20; Open-Nav: 6/8).")
    steps_from_actions: bool = option(
        False,
        help="Open-Nav's budget instead: 6 decisions when the "
        "instruction splits into at most 4 actions, else 8.",
    )
    done_signal: bool = option(
        True,
        help="Stop when progress estimation says every action is complete "
        "(and offer STOP as a choice); off: run until max_steps.",
    )
    direction_text: bool = option(True, help="S_d: describe each candidate's 30-degree sector in words.")
    instruction_comprehension: bool = option(
        True,
        help="CR part 1: goal-directed decomposition with "
        "intent, stop condition and landmark roles (off: a plain split).",
    )
    progress_estimation: bool = option(
        True,
        help="CR part 2: verify actions, track them in order, "
        "re-evaluate, estimate completion (off: history only).",
    )
    ldr: bool = option(
        True, help="Loop detection and recovery: on a detected loop, reflect and choose again."
    )
    loop_distance: float = option(
        0.25, help="d_th, metres: a loop when the agent is this close to an earlier pose ..."
    )
    loop_angle_deg: float = option(30.0, help="theta_th, degrees: ... and its heading is this close too.")
    history_steps: int = option(4, help="Past decisions quoted in each prompt.")
    waypoint_predictor: str = option(
        "geometric",
        help="Continuous worlds' waypoints: geometric (free range from "
        "depth) or learned (a heatmap network, vlnkit llm train-waypoints; needs --waypoint-checkpoint).",
    )
    waypoint_checkpoint: str = option("", help="Folder of the learned waypoint predictor.")
    max_candidates: int = option(5, help="Most waypoints offered per decision.")
    max_objects: int = option(3, help="Most objects named per candidate direction.")
    view_features: str = option(
        "efficientnet",
        help="Image features for LDR's view similarity: "
        "efficientnet (EfficientNet-Lite0, the features extra), histogram "
        "(colour and depth), objects (object names; what the nav-graph worlds use).",
    )
    detector_noise: float = option(
        0.0,
        help="Noisy detector: drop each seen object with this "
        "probability and add a false one with half of it (0: exact labels).",
    )
    seed: int = option(0, help="Seed of the detector noise.")

    def validate(self) -> None:
        self.check_choice("mode", MODES)
        self.check_choice("view_features", VIEW_FEATURES)
        self.check_choice("waypoint_predictor", WAYPOINT_PREDICTORS)
        if self.waypoint_predictor == "learned" and not self.waypoint_checkpoint:
            self.fail("waypoint_checkpoint", "a folder (waypoint_predictor='learned')", "")
        self.check_positive("max_steps", "max_candidates", "max_objects")
        if self.history_steps < 0:
            self.fail("history_steps", "an integer >= 0", self.history_steps)
        if not self.loop_distance > 0:
            self.fail("loop_distance", "metres > 0", self.loop_distance)
        if not 0 < self.loop_angle_deg <= 180:
            self.fail("loop_angle_deg", "degrees in (0, 180]", self.loop_angle_deg)
        if not 0.0 <= self.detector_noise < 1.0:
            self.fail("detector_noise", "a probability in [0, 1)", self.detector_noise)

    def step_budget(self, actions: int) -> int:
        """Decisions allowed for an instruction of ``actions`` decomposed actions."""
        if self.steps_from_actions:
            return 6 if actions <= 4 else 8
        return self.max_steps
