"""The navigator's parts (sectors, waypoints, perception, loops) and whole runs on both worlds (stub LLM)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vlnkit.agents.llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.directions import sector_id
from vlnkit.agents.llm_navigator.evaluate import evaluate
from vlnkit.agents.llm_navigator.ldr import StepMemory, find_loop, most_similar
from vlnkit.agents.llm_navigator.modeling_llm_navigator import naive_split
from vlnkit.agents.llm_navigator.perception import reverie_objects
from vlnkit.agents.llm_navigator.waypoints import WaypointConfig, predict_waypoints
from vlnkit.cli.commands import score
from vlnkit.errors import ConfigError
from vlnkit.llm import LLMConfig
from vlnkit.scenes.objects import ViewpointObject
from vlnkit.scenes.procedural.house import CAMERA_HEIGHT
from vlnkit.scenes.procedural.render import Camera, render
from vlnkit.scenes.procedural.testing import two_room_house


@pytest.mark.parametrize(
    ("deg", "sector"),
    [(-10, 1), (-40, 2), (-100, 4), (-179, 6), (179, 7), (100, 9), (40, 11), (10, 12), (0, 1)],
)
def test_sector_ids_count_counter_clockwise_from_ahead(deg: float, sector: int) -> None:
    assert sector_id(math.radians(deg)) == sector


def test_geometric_waypoints_find_the_door() -> None:
    house = two_room_house()  # living room x 0..5, door at (5, 2) into the bedroom
    cam = Camera(64, 64, hfov=90)
    depths = [
        render(house, (3.5, 2.0, CAMERA_HEIGHT), math.radians(90 + 30 * k), 0.0, camera=cam).depth
        for k in range(12)
    ]  # heading 90 deg looks along +x, at the door
    found = predict_waypoints(depths, 90.0, WaypointConfig(camera_height=CAMERA_HEIGHT))
    assert found and all(w.distance >= 0.25 for w in found)
    ahead = min(found, key=lambda w: abs(w.angle))
    assert abs(math.degrees(ahead.angle)) < 10 and ahead.free_range > 2.0  # through the door, past the wall
    assert all(abs(math.degrees(w.angle)) >= 30 or w is ahead for w in found)  # NMS keeps them apart


def test_reverie_objects_say_side_and_distance() -> None:
    objs = (
        ViewpointObject("1", "sofa", (14, 15), ((10, 0, 200, 200), (300, 0, 50, 50))),
        ViewpointObject("2", "lamp", (14,), ((500, 0, 40, 40),)),
    )
    seen = reverie_objects(objs, 14)
    assert [(o.name, o.side, o.near) for o in seen] == [("sofa", "left", True), ("lamp", "right", False)]


def test_loops_follow_eq6_thresholds() -> None:
    history = [StepMemory(1, np.array([0.0, 0.0, 0.0]), 0.0), StepMemory(2, np.array([2.0, 0.0, 0.0]), 0.0)]
    assert find_loop(history, np.array([0.1, 0.1, 0.0]), math.radians(20), 0.25, 30).step == 1
    assert find_loop(history, np.array([0.1, 0.1, 0.0]), math.radians(40), 0.25, 30) is None
    assert find_loop(history, np.array([0.3, 0.0, 0.0]), 0.0, 0.25, 30) is None
    assert find_loop(history, np.array([0.3, 0.0, 0.0]), 0.0, 0.5, 30).step == 1
    assert most_similar(np.array([1.0, 0.0]), [np.array([0.0, 1.0]), np.array([2.0, 0.1])])[0] == 1


def test_naive_split_cuts_sentences_and_thens() -> None:
    parts = [a["action"] for a in naive_split("Exit the bedroom, then turn left. Stop at the sink.")]
    assert parts == ["Exit the bedroom", "turn left", "Stop at the sink"]


def test_robot_mode_needs_the_continuous_world(stub, tiny_world: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="robot"):
        evaluate(
            tiny_world,
            tmp_path,
            LLMConfig(base_url=stub.base_url),
            LLMNavigatorConfig(mode="robot"),
            task="discrete",
            limit=1,
            progress=False,
        )


@pytest.mark.parametrize("task", ["continuous", "discrete"])
def test_a_run_writes_a_scorable_submission(
    stub, tiny_world: Path, tmp_path: Path, task: str, capsys
) -> None:
    nav = LLMNavigatorConfig(max_steps=3, view_features="histogram" if task == "continuous" else "objects")
    summary = evaluate(
        tiny_world,
        tmp_path,
        LLMConfig(base_url=stub.base_url, concurrency=2),
        nav,
        limit=3,
        task=task,
        progress=False,
    )
    assert summary["episodes"] == 3 and summary["paths"]["parsed"] == summary["decisions"]
    assert 3 <= summary["decisions"] <= 3 * 4  # a comprehension and at most 3 decisions each
    prompts = [
        m["content"] for r in stub.requests for m in r["messages"] if "Candidate directions" in m["content"]
    ]
    assert prompts and all("sees" in p for p in prompts)  # scene text reached the LLM
    capsys.readouterr()
    if task == "continuous":
        score(
            tmp_path / "submission.json",
            Path(summary["episode_file"]),
            None,
            None,
            False,
            3.0,
            world=tiny_world,
        )
    else:
        score(
            tmp_path / "submission.json",
            Path(summary["episode_file"]),
            tiny_world / "connectivity",
            None,
            True,
            3.0,
        )
    printed = json.loads(capsys.readouterr().out)
    assert printed["sr"] == pytest.approx(summary["scores"]["sr"])


def test_ldr_cuts_revisits(stub, tiny_world: Path, tmp_path: Path) -> None:
    """An LLM that always takes the rightmost candidate walks in circles on the graph; LDR breaks some."""
    stub.reply = lambda body: (200, json.dumps(_last_choice(body)))
    loops = {}
    for ldr in (False, True):
        nav = LLMNavigatorConfig(max_steps=8, ldr=ldr, done_signal=False, view_features="objects")
        s = evaluate(
            tiny_world,
            tmp_path / str(ldr),
            LLMConfig(base_url=stub.base_url),
            nav,
            limit=3,
            task="discrete",
            progress=False,
        )
        loops[ldr] = s["loops"]
        assert (s["recoveries"] > 0) == ldr
    assert loops[False] > 0 and loops[True] < loops[False]


def _fill(schema: dict) -> object:
    """The simplest value of a schema: the first enum value, empty text, zeros, the fewest items."""
    if "enum" in schema:
        return schema["enum"][0]
    kind = schema.get("type")
    if kind == "object":
        return {k: _fill(v) for k, v in schema.get("properties", {}).items()}
    if kind == "array":
        return [_fill(schema.get("items", {})) for _ in range(schema.get("minItems", 1))]
    return {"string": "go", "integer": 0, "number": 0.5, "boolean": False}.get(str(kind))


def _last_choice(body: dict) -> object:
    """A schema-valid answer choosing the highest candidate number offered (the rightmost)."""
    schema = body["response_format"]["json_schema"]["schema"]
    value = _fill(schema)
    if isinstance(value, dict) and "choice" in value:
        value["choice"] = schema["properties"]["choice"]["enum"][-1]
    return value
