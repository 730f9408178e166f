"""``record_steps``: the policy's per-step action probabilities, aligned with the trajectory."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vlnkit.datasets.r2r import write_r2r
from vlnkit.datasets.submission import write_submission
from vlnkit.scenes import Scenes
from vlnkit.training.evaluate import greedy_trajectories
from vlnkit.training.rollouts import make_env
from vlnkit.training.testing import TinyConfig, TinyPolicy, grid_episodes
from vlnkit.viewer.runs import parse_steps


class StopsOnThirdStep(TinyPolicy):
    """The tiny policy, made to choose STOP at every agent's third decision."""

    def start(self, batch):  # type: ignore[no-untyped-def]
        self.calls = 0
        return super().start(batch)

    def step(self, batch, state):  # type: ignore[no-untyped-def]
        out = super().step(batch, state)
        self.calls += 1
        if self.calls == 3:
            out.logits[:, -1] = 50.0  # STOP is the last action
        return out


def _rollouts(grid: Scenes, record: bool, count: int = 10, stop: bool = False) -> list[dict]:
    torch.manual_seed(0)
    policy = (StopsOnThirdStep if stop else TinyPolicy)(TinyConfig())
    env = make_env(policy, grid, ["grid"], 4, max_steps=6)  # 10 episodes: the last batch is padded
    return greedy_trajectories(policy, env, grid_episodes()[:count], torch.device("cpu"), record_steps=record)


@pytest.mark.parametrize("stop", [False, True], ids=["truncated", "stopped"])
def test_steps_follow_the_trajectory_and_name_the_chosen_action(grid: Scenes, stop: bool) -> None:
    plain, recorded = _rollouts(grid, False, stop=stop), _rollouts(grid, True, stop=stop)
    assert [r["trajectory"] for r in recorded] == [r["trajectory"] for r in plain]  # recording: no change
    assert len(recorded) == 10
    assert {len(r["trajectory"]) for r in recorded} == ({3} if stop else {7})
    for record in recorded:
        traj, steps = record["trajectory"], record["steps"]
        assert len(steps) == len(traj)
        for t, step in enumerate(steps):
            if step is None:  # only a truncated episode's end has no decision
                assert t == len(traj) - 1 == 6
                continue
            scores = step["scores"]
            assert abs(sum(scores.values()) - 1) < 1e-3 or len(scores) == 8  # rounded to 4 places
            chosen = max(scores, key=scores.__getitem__)
            assert chosen == (traj[t + 1][0] if t + 1 < len(traj) else "STOP"), (t, scores, traj)


def test_the_viewer_reads_recorded_steps(grid: Scenes, tmp_path: Path) -> None:
    recorded = _rollouts(grid, True, count=4)
    path = tmp_path / "sub.json"
    write_submission(path, recorded)
    write_r2r(tmp_path / "episodes.json", grid_episodes()[:4])
    steps = parse_steps(recorded, path)
    assert set(steps) == {r["instr_id"] for r in recorded}
    assert all(len(steps[r["instr_id"]]) == len(r["trajectory"]) for r in recorded)
