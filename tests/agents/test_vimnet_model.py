"""VIM-Net on a tiny procedural world: ablation switches, gradients, self-tuning validity, bad input, CLI."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from vlnkit.agents.follower import Follower, FollowerConfig
from vlnkit.agents.policy import GreedyPolicyAgent
from vlnkit.agents.vimnet import VimNet, VimNetConfig
from vlnkit.agents.vimnet.retune import retune_checkpoint
from vlnkit.agents.vimnet.signals import GoalOracle, record_moves
from vlnkit.cli.main import app
from vlnkit.datasets import load_episodes
from vlnkit.datasets.episode import Episode
from vlnkit.errors import ConfigError
from vlnkit.evaluation import score_submission
from vlnkit.scenes import Scenes
from vlnkit.training.agents import DataSources, builders_for, fit_config, load_policy
from vlnkit.training.checkpoint import seed_everything
from vlnkit.training.evaluate import greedy_trajectories, submission_of
from vlnkit.training.rollouts import make_env, run_rollout, step_uniforms

runner = CliRunner()
CPU = torch.device("cpu")


@dataclasses.dataclass
class World:
    path: Path
    scenes: Scenes
    episodes: list[Episode]
    sources: DataSources


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    """A two-house procedural world without rendered features (objects and rooms), ~8 s."""
    from vlnkit.worlds.build import build_world
    from vlnkit.worlds.config import WorldConfig

    out = tmp_path_factory.mktemp("world")
    config = WorldConfig(houses=2, seed=0, paths_per_house=16, features=False, continuous=False)
    build_world(config, out, progress=False, log=lambda _: None)
    episodes = load_episodes(out / "r2r" / "R2R_train.json")
    return World(out, Scenes(out / "connectivity"), episodes, DataSources(objects=out / "reverie" / "BBox"))


def _model(world: World, sources: DataSources | None = None, **changes: object) -> VimNet:
    seed_everything(0)
    config = fit_config(VimNetConfig(hidden_size=32, **changes), world.episodes, sources or world.sources)
    return VimNet(config)  # type: ignore[arg-type]


def _env(world: World, model: torch.nn.Module, batch: int, sources: DataSources | None = None):  # type: ignore[no-untyped-def]
    scans = sorted({e.scan for e in world.episodes})
    return make_env(model, world.scenes, scans, batch, builders=builders_for(sources or world.sources))  # type: ignore[arg-type]


def _teacher_logits(model: torch.nn.Module, env, episodes: list[Episode]) -> torch.Tensor:  # type: ignore[no-untyped-def]
    u = step_uniforms([0], env.unwrapped.config.max_steps, len(episodes))
    return run_rollout(model, env, episodes, "teacher", u, CPU).logits  # type: ignore[arg-type]


def test_with_every_module_off_it_scores_exactly_as_its_follower(world: World) -> None:
    model = _model(world, vmat=False, tmat=False, self_tuning=False).eval()
    fc = model.config
    shared = {f.name: getattr(fc, f.name) for f in dataclasses.fields(FollowerConfig)}
    follower = Follower(FollowerConfig(**shared))
    follower.load_state_dict(model.state_dict(), strict=False)
    follower.eval()
    env = _env(world, model, 6)
    with torch.no_grad():
        ours = _teacher_logits(model, env, world.episodes[:6])
        theirs = _teacher_logits(follower, env, world.episodes[:6])
    assert torch.equal(ours, theirs)


def test_matching_changes_the_scores_and_both_stages_train_the_matchers(world: World) -> None:
    episodes = world.episodes[:4]
    for stage in ("joint", "matchers"):
        model = _model(world, stage=stage)
        env = _env(world, model, 4)
        logits = _teacher_logits(model, env, episodes)  # (T, B, K+1)
        assert logits.shape[1:2] == (4,) and torch.isfinite(logits.amax(-1)).all()
        logits.clamp(min=-50).logsumexp(-1).sum().backward()
        assert model.vmatcher.out[0].weight.grad.abs().sum() > 0  # type: ignore[union-attr]
        assert model.tmatcher.cnn[0].weight.grad.abs().sum() > 0  # type: ignore[union-attr]
        follower_grad = model.key.weight.grad
        if stage == "matchers":  # the action scores are the matchers' alone
            assert follower_grad is None or follower_grad.abs().sum() == 0
        else:
            assert follower_grad is not None and follower_grad.abs().sum() > 0


def test_a_panorama_without_objects_leaves_v_mat_silent(world: World) -> None:
    no_objects = DataSources()  # the env has no object builder: every view shows nothing
    vmat_only = _model(world, no_objects, tmat=False, self_tuning=False).eval()
    plain = _model(world, no_objects, vmat=False, tmat=False, self_tuning=False).eval()
    plain.load_state_dict(vmat_only.state_dict())
    env = _env(world, vmat_only, 4, no_objects)
    with torch.no_grad():
        assert torch.equal(_teacher_logits(vmat_only, env, world.episodes[:4]),
                           _teacher_logits(plain, env, world.episodes[:4]))


def test_a_step_back_returns_to_the_previous_viewpoint_and_is_valid_for_the_scorer(world: World) -> None:
    # threshold 0.99: every forward move scores low, so the first is undone at once (one step back allowed)
    model = _model(world, self_tuning=True, backtrack_threshold=0.99, backtrack_patience=1,
                   max_backtracks=1).eval()
    episodes = world.episodes[:8]
    env = _env(world, model, 8)
    records = greedy_trajectories(model, env, episodes, CPU)
    _, summary = score_submission(submission_of(records), episodes, world.scenes)  # valid: no error
    stepped_back = 0
    for record, episode in zip(records, episodes, strict=True):
        graph = world.scenes[episode.scan]
        vps = [p[0] for p in record["trajectory"]]
        vps = [v for k, v in enumerate(vps) if k == 0 or v != vps[k - 1]]
        assert all(graph.has_edge(graph.idx(a), graph.idx(b)) for a, b in itertools.pairwise(vps))
        if len(vps) >= 3 and vps[2] == vps[0]:  # start -> a -> back to the start
            stepped_back += 1
            assert len(vps) == 3 or vps[3] != vps[1]  # the abandoned move is not taken again
    assert stepped_back >= 6, [r["trajectory"] for r in records]
    assert summary["tl"] > 0


def test_a_step_back_restores_the_matching_state_of_the_place(world: World) -> None:
    model = _model(world, self_tuning=True, backtrack_threshold=0.99, max_backtracks=1).eval()
    env = _env(world, model, 4)
    agent = GreedyPolicyAgent(model, CPU)
    obs, _ = env.reset(options={"episodes": world.episodes[:4]})
    start = np.asarray(obs["viewpoint"]).copy()
    agent.begin(obs)
    for step in range(3):
        actions = agent.act(obs)
        if step == 2:
            back = np.asarray(obs["viewpoint"]) == start
            assert back.any()
            assert torch.allclose(agent._state.pos[torch.from_numpy(back)], torch.zeros(1, 2), atol=1e-5)
            assert (agent._state.seg_steps[torch.from_numpy(back)] == 0).all()
        obs, *_ = env.step(actions)


@pytest.mark.parametrize("at_stop", [False, True])
def test_an_agent_that_chooses_stop_is_not_sent_back_unless_asked(world: World, at_stop: bool) -> None:
    model = _model(world, self_tuning=True, backtrack_at_stop=at_stop).eval()
    env = _env(world, model, 2)
    obs, _ = env.reset(options={"episodes": world.episodes[:2]})
    batch = model.prepare(obs, CPU)
    state = model.start(batch)
    assert state.tuning is not None
    cands = batch["candidate_viewpoint"]  # (2, K)
    for b in range(2):  # both came by a low move from the place behind their first candidate
        state.tuning.stack[b].append({"viewpoint": int(cands[b, 0])})
        state.tuning.low[b] = 1
    logits = torch.zeros(2, cands.shape[1] + 1)
    logits[0, -1] = 5.0  # agent 0 chooses STOP
    logits[1, 1 if cands.shape[1] > 1 else 0] = 5.0  # agent 1 a move
    out = model._self_tune(batch, state, logits).argmax(-1).tolist()
    assert out[1] == 0  # sent back to its previous place
    assert out[0] == (0 if at_stop else cands.shape[1])  # STOP respected unless backtrack_at_stop


def test_recorded_moves_are_the_greedy_trajectories_moves_with_their_off_path_labels(world: World) -> None:
    model = _model(world, backtrack_signal="val").eval()
    episodes = world.episodes[:8]
    moves = record_moves(model, _env(world, model, 8), episodes, world.scenes, CPU)
    records = greedy_trajectories(model, _env(world, model, 8), episodes, CPU)  # the same greedy walk
    off = []
    for record, episode in zip(records, episodes, strict=True):
        graph = world.scenes[episode.scan]
        dist = graph.distances[:, graph.idx(episode.path[-1])]
        vps = [p[0] for p in record["trajectory"]]
        vps = [graph.idx(v) for k, v in enumerate(vps) if k == 0 or v != vps[k - 1]]
        off += [not dist[b] < dist[a] - 1e-3 for a, b in itertools.pairwise(vps)]
    assert sorted(moves["off"].tolist()) == sorted(off) and len(off) > 8
    assert all(((moves[k] >= 0) & (moves[k] <= 1)).all() for k in ("val", "margin", "prob"))
    with pytest.raises(ConfigError, match="record_moves"):
        record_moves(_model(world, backtrack_signal="margin"), _env(world, model, 8), episodes, world.scenes,
                     CPU)


def test_the_goal_oracle_steps_back_after_exactly_the_off_path_moves(world: World) -> None:
    model = _model(world, self_tuning=True, backtrack_threshold=0.5, max_backtracks=1).eval()
    episodes = world.episodes[:8]
    env = _env(world, model, 8)
    model._signal = GoalOracle(episodes, world.scenes, env.tables.viewpoint_ids, 8)  # type: ignore[assignment]
    records = greedy_trajectories(model, env, episodes, CPU)
    backs = 0
    for record, episode in zip(records, episodes, strict=True):
        graph = world.scenes[episode.scan]
        dist = graph.distances[:, graph.idx(episode.path[-1])]
        vps = [p[0] for p in record["trajectory"]]
        vps = [graph.idx(v) for k, v in enumerate(vps) if k == 0 or v != vps[k - 1]]
        off = [not dist[b] < dist[a] - 1e-3 for a, b in itertools.pairwise(vps)]
        first = off.index(True) if True in off else None
        end = len(vps) - 2 if first is None else first
        assert all(vps[i + 2] != vps[i] for i in range(end))  # no on-path move was undone
        if first is not None and first + 2 < len(vps):  # then undone at once (it did not stop there)
            assert vps[first + 2] == vps[first]
            backs += 1
    assert backs >= 2


def test_bad_configs_and_states_are_refused(world: World) -> None:
    with pytest.raises(ConfigError, match="raster_size"):
        VimNetConfig(raster_size=10)
    with pytest.raises(ConfigError, match="stage"):
        VimNetConfig(stage="both")
    with pytest.raises(ConfigError, match="stage"):
        VimNetConfig(stage="matchers", vmat=False, tmat=False)
    with pytest.raises(ConfigError, match="lam"):
        VimNetConfig(lam=-1.0)
    model = _model(world)
    env = _env(world, model, 2)
    obs, _ = env.reset(options={"episodes": world.episodes[:2]})
    batch = model.prepare(obs, CPU)
    follower_state = Follower.start(model, batch)
    with pytest.raises(ConfigError, match="VimNetState"):
        model.step(batch, follower_state)


def test_vlnkit_train_vimnet_matchers_then_joint_then_eval_and_score(world: World, tmp_path: Path) -> None:
    graphs = ["--connectivity", str(world.path / "connectivity")]
    flags = ["--episodes", str(world.path / "r2r" / "R2R_train.json"), *graphs, "--objects",
             str(world.path / "reverie" / "BBox"), "--batch-size", "8", "--lr", "0.001", "--no-progress-bar",
             "--no-tensorboard", "--cpu-threads", "1", "--hidden-size", "32"]
    first, second, sub = tmp_path / "matchers", tmp_path / "joint", tmp_path / "sub.json"
    out = runner.invoke(app, ["train", "vimnet", "--out", str(first), "--iterations", "6",
                              "--stage", "matchers", *flags])
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["train", "vimnet", "--out", str(second), "--iterations", "6",
                              "--stage", "joint", "--init-from", str(first / "checkpoint"), *flags])
    assert out.exit_code == 0, out.output
    model = json.loads((second / "config.json").read_text())["model"]
    assert model["stage"] == "joint" and model["vmat"] and model["tmat"] and model["features"]["use_objects"]
    val = str(world.path / "r2r" / "R2R_val_unseen.json")
    out = runner.invoke(app, ["eval", str(second / "checkpoint"), "--episodes", val, "--out", str(sub),
                              *graphs])
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["score", str(sub), "--episodes", val, *graphs])
    assert out.exit_code == 0, out.output
    assert "spl" in out.output.lower()
    # evaluation-time settings: a retuned copy of the checkpoint, evaluated by `vlnkit eval` as it is
    tuned = retune_checkpoint(second / "checkpoint", tmp_path / "tuned", self_tuning=True, lam=0.4,
                              backtrack_signal="prob", backtrack_threshold=0.9)
    policy, _ = load_policy(tuned)
    c = policy.config  # type: ignore[attr-defined]
    assert (c.self_tuning, c.lam, c.backtrack_signal) == (True, 0.4, "prob")
    out = runner.invoke(app, ["eval", str(tuned), "--episodes", val, "--out", str(tmp_path / "t.json"),
                              "--objects", str(world.path / "reverie" / "BBox"), *graphs])
    assert out.exit_code == 0, out.output
    plain, retuned = (json.loads(f.read_text()) for f in (sub, tmp_path / "t.json"))
    assert plain != retuned  # threshold 0.9 on the agent's probabilities: it steps back
    with pytest.raises(ConfigError, match="hidden_size"):
        retune_checkpoint(second / "checkpoint", tmp_path / "bad", hidden_size=8)
    with pytest.raises(ConfigError, match="backtrack_signal"):
        retune_checkpoint(second / "checkpoint", tmp_path / "bad", backtrack_signal="entropy")
