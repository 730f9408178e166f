"""The learned waypoint predictor: heatmap bookkeeping, NMS, matching, checkpoints, training, the switch."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from vlnkit.agents.llm_navigator import LLMNavigatorConfig
from vlnkit.agents.llm_navigator.evaluate import evaluate
from vlnkit.agents.llm_navigator.learned_waypoints import (
    LearnedWaypointPredictor,
    WaypointNet,
    WaypointNetConfig,
    peaks,
    target_heatmap,
)
from vlnkit.agents.llm_navigator.waypoint_training import (
    WaypointTrainConfig,
    load_samples,
    matched,
    node_samples,
    scores,
    train,
)
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.llm import LLMConfig
from vlnkit.scenes.procedural.generator import generate_house
from vlnkit.scenes.procedural.navgraph import build_navgraph

TINY = WaypointTrainConfig(train_houses=1, val_houses=1, test_houses=1, max_nodes=2, epochs=2, batch_size=4)


def test_target_peaks_at_the_waypoint_bins() -> None:
    cfg = WaypointNetConfig()
    heat = target_heatmap([(math.radians(90), 1.0), (math.radians(-45), 3.0)], cfg)  # (120, 12)
    assert heat.shape == (120, 12)
    assert heat[30, 3] == pytest.approx(1.0)  # 90 deg right = bin 30; 1.0 m = bin 3
    assert heat[105, 11] == pytest.approx(1.0)  # 45 deg left = 315 deg = bin 105; 3 m = bin 11
    assert heat[60].max() < 1e-3  # nothing behind


def test_the_network_turns_with_the_panorama() -> None:
    torch.manual_seed(0)
    net = WaypointNet(WaypointNetConfig(channels=4, hidden=16)).eval()
    x = torch.rand(2, 12, 32, 32)  # (B, 12, 32, 32)
    with torch.no_grad():
        turned = net(torch.roll(x, -1, dims=1))  # the panorama seen from 30 degrees further right
        base = net(x)
    assert torch.allclose(turned, torch.roll(base, -10, dims=1), atol=1e-5)  # = the heatmap 10 bins over


def test_nms_keeps_separate_peaks_above_the_threshold() -> None:
    cfg = WaypointNetConfig(nms_bins=5, threshold=0.3)
    heat = np.zeros((120, 12), dtype=np.float32)
    heat[10, 2], heat[12, 5], heat[40, 7], heat[80, 1] = 0.9, 0.8, 0.6, 0.2
    assert peaks(heat, cfg, max_count=5) == [(10, 2, pytest.approx(0.9)), (40, 7, pytest.approx(0.6))]
    assert len(peaks(heat, cfg, max_count=1)) == 1
    way = LearnedWaypointPredictor(WaypointNet(cfg)).from_heatmap(heat, 5)
    assert [(round(math.degrees(w.angle)), w.distance, w.view) for w in way] == [(30, 0.75, 1), (120, 2.0, 4)]


def test_matching_is_one_to_one_within_the_radius() -> None:
    truth = [(0.0, 2.0), (math.radians(90), 1.0)]
    assert matched([(0.0, 2.2), (0.0, 1.9)], truth, 0.5) == 1  # two near one neighbour: one hit
    assert matched([(math.radians(90), 1.0), (math.radians(180), 1.0)], truth, 0.5) == 1
    s = scores([[(0.0, 2.2), (math.radians(180), 1.0)], []], [truth, [(0.0, 1.0)]], 0.5)
    assert (s["precision"], s["recall"], s["candidates"]) == (0.5, pytest.approx(1 / 3, abs=1e-4), 1.0)


def test_ground_truth_points_at_the_neighbours() -> None:
    house = build_navgraph(generate_house(700_123))
    rng = np.random.default_rng(0)
    for (x, y, z), _, head, rel in node_samples(house, rng, 5):
        i = next(k for k, v in enumerate(house.viewpoints) if (v.x, v.y, v.z) == (x, y, z))
        near = {j for a, b in house.edges for j in (a, b) if i in (a, b) and j != i}
        ends = [(x + d * math.sin(head + a), y + d * math.cos(head + a)) for a, d in rel]
        vps = house.viewpoints
        for px, py in ends:
            assert any(math.hypot(px - vps[j].x, py - vps[j].y) < 1e-6 for j in near)
        assert all(0 < d <= 3.0 + 1e-9 for _, d in rel)  # edges are at most 3 m


def test_a_checkpoint_round_trips_and_a_missing_one_is_named(tmp_path: Path) -> None:
    torch.manual_seed(1)
    pred = LearnedWaypointPredictor(WaypointNet(WaypointNetConfig(channels=4, hidden=16, threshold=0.1)))
    pred.save(tmp_path / "wp")
    depths = [np.full((64, 64), 2.0 + k / 12, dtype=np.float32) for k in range(12)]
    again = LearnedWaypointPredictor.load(tmp_path / "wp")
    assert again.predict(depths) == pred.predict(depths)
    with pytest.raises(DataFormatError, match="train-waypoints"):
        LearnedWaypointPredictor.load(tmp_path / "nothing")
    with pytest.raises(ConfigError, match="waypoint_checkpoint"):
        LLMNavigatorConfig(waypoint_predictor="learned")


def test_training_writes_a_predictor_the_navigator_uses(stub, tiny_world: Path, tmp_path: Path) -> None:
    torch.set_num_threads(1)
    report = train(TINY, tmp_path / "wp", log=lambda _: None)
    assert report["loss_curve"][-1] < report["loss_curve"][0]
    assert set(report["test"]) == {"learned", "geometric"}
    assert len(load_samples(tmp_path / "wp" / "panoramas_test.npz").truth) == 2
    nav = LLMNavigatorConfig(
        max_steps=1, view_features="histogram", waypoint_predictor="learned",
        waypoint_checkpoint=str(tmp_path / "wp"),
    )
    summary = evaluate(tiny_world, tmp_path / "run", LLMConfig(base_url=stub.base_url), nav, limit=1,
                       task="continuous", progress=False)
    assert summary["episodes"] == 1 and summary["paths"]["fallback"] == 0


def test_the_train_waypoints_command_writes_a_loadable_predictor(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from vlnkit.cli.main import app

    args = ["llm", "train-waypoints", "--out", str(tmp_path / "wp"), "--train-houses", "1", "--val-houses",
            "1", "--test-houses", "1", "--max-nodes", "1", "--epochs", "1", "--net-channels", "4"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert LearnedWaypointPredictor.load(tmp_path / "wp").config.channels == 4
    bad = CliRunner().invoke(app, [*args[:4], "--epochs", "0"])
    assert bad.exit_code != 0 and "epochs" in bad.output
