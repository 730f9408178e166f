"""The navigator's worlds: continuous procedural houses (renders, waypoints) and nav-graphs (REVERIE objects).

:class:`HouseWorld` renders a 12-view RGB-D panorama at the agent's pose, predicts waypoints
from its depth (:mod:`.waypoints`), names the objects of each waypoint's view from the
semantic maps, and walks to a chosen waypoint with the continuous env's own actions (turns of
15 degrees, then forward steps of 0.25 m). In robot mode it offers the paper's robot actions
instead: forward 0.25 m, turn left 30, turn right 30. :class:`GraphWorld` offers a panoramic
env's nav-graph candidates, described by the REVERIE objects of the view that sees each.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from vlnkit.agents.base import Observations
from vlnkit.agents.llm_navigator.configuration_llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.ldr import EfficientNetFeatures, histogram_feature, name_feature
from vlnkit.agents.llm_navigator.learned_waypoints import LearnedWaypointPredictor
from vlnkit.agents.llm_navigator.perception import (
    Candidate,
    frame_objects,
    frame_room,
    noisy,
    reverie_objects,
)
from vlnkit.agents.llm_navigator.waypoints import WaypointConfig, predict_waypoints
from vlnkit.envs.continuous import ContinuousEnv
from vlnkit.envs.panoramic import PanoramicEnv
from vlnkit.errors import ConfigError
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT, House
from vlnkit.scenes.procedural.render import Camera, Frame, render

VIEW_CAMERA = Camera(64, 64, hfov=90)  # small, as the LLM reads words and LDR compares pooled features
ROBOT_ACTIONS = (
    ("move forward 0.25 m", 0.0, 0.25),
    ("turn left 30 degrees", -math.pi / 6, 0.0),
    ("turn right 30 degrees", math.pi / 6, 0.0),
)


class HouseWorld:
    """Candidates on the continuous env's procedural houses (``house(scan)`` gives the geometry)."""

    stop_action = ContinuousEnv.STOP

    def __init__(
        self,
        env: ContinuousEnv,
        house: Callable[[str], House],
        config: LLMNavigatorConfig,
        waypoints: WaypointConfig | None = None,
        camera: Camera = VIEW_CAMERA,
    ) -> None:
        self.env, self.house, self.config = env, house, config
        self.waypoints = waypoints if waypoints is not None else WaypointConfig(camera_height=CAMERA_HEIGHT)
        self.camera = camera
        self._features = EfficientNetFeatures() if config.view_features == "efficientnet" else None
        self._learned = (
            LearnedWaypointPredictor.load(config.waypoint_checkpoint)
            if config.waypoint_predictor == "learned"
            else None
        )

    def pose(self, obs: Observations, b: int) -> tuple[np.ndarray, float]:
        """Position (3,) and heading of agent ``b``."""
        return np.asarray(obs["position"][b], dtype=np.float64), float(obs["heading"][b])

    def panorama(self, obs: Observations, b: int) -> tuple[House, list[Frame]]:
        """The agent's house and its 12 level views, view k looking 30 k degrees right of ahead."""
        scan, storey = self.env.keys[int(obs["scan"][b])]
        house = self.house(scan)
        x, y, z = (float(v) for v in obs["position"][b])
        head = float(obs["heading"][b])
        frames = [
            render(
                house,
                (x, y, z + CAMERA_HEIGHT),
                head + math.radians(30 * k),
                0.0,
                camera=self.camera,
                storey=storey,
            )
            for k in range(12)
        ]
        return house, frames

    def _feature(self, frames: list[Frame]) -> list[np.ndarray]:
        if self.config.view_features == "efficientnet" and self._features is not None:
            return self._features([f.rgb for f in frames])
        return [histogram_feature(f.rgb, f.depth) for f in frames]

    def candidates(
        self, obs: Observations, b: int, config: LLMNavigatorConfig, rng: np.random.Generator
    ) -> list[Candidate]:
        """Waypoints (or robot actions) with what each one's view shows."""
        house, frames = self.panorama(obs, b)
        if config.mode == "robot":
            picks: list[tuple[str, float, float, int]] = [
                (label, a, d, round(math.degrees(a) / 30) % 12) for label, a, d in ROBOT_ACTIONS
            ]
        else:
            depths = [f.depth for f in frames]
            found = (
                self._learned.predict(depths, max_count=config.max_candidates)
                if self._learned is not None
                else predict_waypoints(
                    depths, self.camera.fov_degrees[0], self.waypoints, max_count=config.max_candidates
                )
            )
            picks = [("", w.angle, w.distance, w.view) for w in found]
        views = sorted({view for *_, view in picks})
        feats = dict(zip(views, self._feature([frames[v] for v in views]), strict=True))
        out = []
        for k, (label, angle, dist, view) in enumerate(picks):
            objects = noisy(frame_objects(frames[view], house), rng, config.detector_noise)
            out.append(
                Candidate(angle, dist, objects, frame_room(frames[view], house), feats[view], k, label)
            )
        return out

    def actions_to(self, candidate: Candidate) -> list[int]:
        """Turns of 15 degrees toward the candidate, then forward steps of 0.25 m."""
        turn, step = self.env.config.turn_angle, self.env.config.forward_step
        n = round(candidate.angle / turn)
        turns = [ContinuousEnv.RIGHT] * n if n > 0 else [ContinuousEnv.LEFT] * -n
        return turns + [ContinuousEnv.FORWARD] * round(candidate.distance / step)


class GraphWorld:
    """Candidates of a panoramic nav-graph env, described by REVERIE objects (none without annotations)."""

    stop_action = PanoramicEnv.STOP

    def __init__(
        self, env: PanoramicEnv, annotations: ObjectAnnotations | None, config: LLMNavigatorConfig
    ) -> None:
        if config.mode == "robot":
            raise ConfigError(
                "LLMNavigatorConfig.mode='robot' needs the continuous world (it moves "
                "0.25 m and turns 30 degrees); nav-graph worlds take mode='waypoint'"
            )
        self.env, self.annotations = env, annotations

    def pose(self, obs: Observations, b: int) -> tuple[np.ndarray, float]:
        """The viewpoint's position (3,) and the agent's heading."""
        return self.env.tables.positions[int(obs["viewpoint"][b])], float(obs["heading"][b])

    def candidates(
        self, obs: Observations, b: int, config: LLMNavigatorConfig, rng: np.random.Generator
    ) -> list[Candidate]:
        """Each neighbouring viewpoint, with the objects of the view that sees it."""
        t = self.env.tables
        scan, vp = t.scans[int(obs["scan"][b])], t.viewpoint_ids[int(obs["viewpoint"][b])]
        annotated: Any = self.annotations.objects(scan, vp) if self.annotations is not None else ()
        out = []
        for k in range(int(obs["candidate_count"][b])):
            view = int(obs["candidate_view_index"][b, k])
            objects = noisy(reverie_objects(annotated, view), rng, config.detector_noise)
            out.append(
                Candidate(
                    float(obs["candidate_rel_heading"][b, k]),
                    float(obs["candidate_distance"][b, k]),
                    objects,
                    None,
                    name_feature([o.name for o in objects]),
                    k,
                )
            )
        return out

    def actions_to(self, candidate: Candidate) -> list[int]:
        """Move to the candidate viewpoint (one panoramic action)."""
        return [candidate.target]
