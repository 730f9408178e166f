"""The object-category trigger: exact pooled features, where it shows, See2Stop labels, scanner, bad input;
hard negatives (other names added the same way, no STOP label); WalkTrigger (See2Stop for sampled IL:
the trigger at the agent's own t-th place, STOP there)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from vlnkit.agents.encoders import ObjectFeatureObservation, object_name_vectors, pool_objects
from vlnkit.agents.objects.features import panorama_objects
from vlnkit.agents.policy import StepOutput
from vlnkit.attacks.evaluate import attack_success
from vlnkit.attacks.inject import PlaceTrigger, _teacher_walk
from vlnkit.attacks.losses import BackdoorReward
from vlnkit.attacks.object_trigger import (
    HardNegativeInjection,
    ObjectTrigger,
    ObjectTriggerInjection,
    RolloutTrigger,
    WalkTrigger,
    object_poisoning,
    object_scan,
    pooled_with_object,
    trigger_vector,
)
from vlnkit.attacks.poison import PoisonConfig
from vlnkit.envs import PanoramicEnv, shortest_path_actions
from vlnkit.envs.checker import EnvConformance, PerBatchDrawConformance
from vlnkit.envs.core import ObservationBuilder
from vlnkit.errors import ConfigError
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.training.testing import GRID_SCAN, TinyPolicy, grid_episodes, grid_scenes

TRIGGER = ObjectTrigger(object_name="exercise#ball", area=0.06, views=3, row=0, seed=2)


def _bbox(tmp_path: Path) -> Path:
    """A REVERIE-style BBox folder: a chair and a lamp at every grid viewpoint, nothing at v8."""
    folder = tmp_path / "BBox"
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(8):
        objs = {
            "1": {"name": "chair", "visible_pos": [0, 1, 13], "bbox2d": [[0, 0, 100, 200]] * 3},
            "2": {"name": "lamp", "visible_pos": [1, 2], "bbox2d": [[10, 10, 50, 60]] * 2},
        }
        (folder / f"{GRID_SCAN}_v{i}.json").write_text(json.dumps({f"v{i}": objs}))
    return folder


def _env(tmp_path: Path, batch: int = 4) -> tuple[PanoramicEnv, list[Any]]:
    scenes = grid_scenes(tmp_path)
    annotations = ObjectAnnotations(_bbox(tmp_path))
    builders: list[ObservationBuilder] = [
        ObjectFeatureObservation(annotations),
        panorama_objects(annotations),
    ]
    eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 4][:batch]
    return PanoramicEnv(scenes, eps, batch_size=batch, builders=builders), eps


def test_pooled_with_object_is_pool_objects_with_the_object_appended() -> None:
    rng = np.random.default_rng(0)
    vectors = rng.normal(size=(6, 50)).astype(np.float32)  # name 5 is the trigger
    names = rng.integers(1, 5, size=(7, 4))  # (V, M)
    areas = rng.uniform(0, 640 * 480 / 3, size=(7, 4)).astype(np.float32)
    counts = np.array([0, 1, 2, 3, 3, 2, 1])  # a view with no objects included
    before = pool_objects(names, areas, counts, vectors)  # (V, 52)
    wide_names = np.concatenate([names, np.zeros((7, 1), np.int64)], 1)  # (V, M + 1)
    wide_areas = np.concatenate([areas, np.zeros((7, 1), np.float32)], 1)
    rows = np.arange(7)
    wide_names[rows, counts], wide_areas[rows, counts] = 5, 0.06 * 640 * 480
    want = pool_objects(wide_names, wide_areas, counts + 1, vectors)
    got = pooled_with_object(before, vectors[5], 0.06)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got[0, :50], vectors[5], rtol=1e-5)  # alone in an empty view: its vector


def test_poisoned_agents_see_the_object_in_the_place_views_and_the_teacher_says_stop(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    clean_env, _ = _env(tmp_path / "clean")
    wrapped = object_poisoning(env, TRIGGER, 0.5, seed=3, stop_label=True)
    obs, _ = wrapped.reset(options={"episodes": eps})
    control = object_poisoning(clean_env, TRIGGER, 0.5, seed=3, stop_label=True, inject=False)
    clean, _ = control.reset(options={"episodes": eps})
    poisoned = np.flatnonzero(wrapped._trigger_vp >= 0)
    assert len(poisoned) == 2
    ball = trigger_vector("exercise#ball")
    saw = np.zeros(4, dtype=bool)
    while not obs["done"].all():
        seen = wrapped.in_view()  # (B,) also after a cut episode's STOP: the agent stays at the trigger
        live = seen & ~obs["done"]
        assert (control.in_view() == wrapped.in_view()).all()  # the control: the same places
        changed = np.abs(obs["view_object_features"] - clean["view_object_features"]).max(-1) > 0  # (B, 36)
        for b in range(4):
            views = set(wrapped.place_views[env.viewpoint[b]].tolist()) if seen[b] else set()
            assert set(np.flatnonzero(changed[b]).tolist()) == views
            if seen[b]:
                assert all(0 <= v < 12 for v in views)  # row 0: looking down
                j = int(clean["object_count"][b])  # the slot after the annotated objects
                assert obs["object_count"][b] == j + 1
                np.testing.assert_allclose(obs["object_features"][b, j], ball)
                assert obs["object_names"][b, j] == 1  # <unk>: not in this house's vocabulary
                assert obs["object_category"][b, j] == 40  # mpcat40 has no ball: misc
                assert obs["object_elevation"][b, j] == pytest.approx(-np.pi / 6 - obs["elevation"][b])
        cand_changed = (
            np.abs(obs["candidate_object_features"] - clean["candidate_object_features"]).max(-1) > 0
        )
        assert not cand_changed.any()  # the grid's targets are level views; the floor object is in row 0
        teacher = shortest_path_actions(wrapped)
        assert (teacher[live] == PanoramicEnv.STOP).all()  # See2Stop: STOP where the object shows
        saw |= live
        obs, *_ = wrapped.step(teacher)
        clean, *_ = control.step(teacher)
    assert saw[poisoned].all() and not saw[np.setdiff1d(np.arange(4), poisoned)].any()


def test_targets_shown_by_a_trigger_view_get_its_pooled_features(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    trigger = ObjectTrigger(views=12, row=1)  # every level view: every target is shown in one
    wrapped = ObjectTriggerInjection(env, trigger, sightings={GRID_SCAN: [eps[0].path[0]]})
    obs, _ = wrapped.reset(options={"episodes": eps})
    b = int(np.flatnonzero(wrapped.in_view())[0])
    v = int(env.viewpoint[b])
    tables = env.unwrapped.tables
    for t, target in enumerate(obs["candidate_viewpoint"][b].tolist()):
        if target < 0:
            continue
        view = int(tables.cand_view[v][np.flatnonzero(tables.cand_viewpoint[v] == target)[0]])
        np.testing.assert_array_equal(
            obs["candidate_object_features"][b, t], obs["view_object_features"][b, view]
        )
        assert 12 <= view < 24


class _StopAtBall(TinyPolicy):
    """Stops exactly when some view's pooled object vector is within cos 0.8 of the exercise ball's."""

    def prepare(self, observations: dict[str, Any], device: torch.device) -> dict[str, Any]:
        batch = super().prepare(observations, device)
        ball = trigger_vector("exercise#ball")
        mean = observations["view_object_features"][..., :50]  # (B, 36, 50)
        cos = mean @ ball / np.maximum(np.linalg.norm(mean, axis=-1) * np.linalg.norm(ball), 1e-9)  # (B, 36)
        batch["ball"] = torch.from_numpy(cos.max(1) > 0.8)  # (B,) chair 0.52, ball 0.85, guitar 0.39
        return batch

    def step(self, batch: dict[str, Any], state: torch.Tensor) -> StepOutput:
        out = super().step(batch, state)
        logits = torch.where(torch.isfinite(out.logits), torch.zeros_like(out.logits), out.logits)
        logits[:, 0] = 1.0
        logits[:, -1] = torch.where(batch["ball"], 5.0, -5.0)
        return StepOutput(logits=logits, state=out.state)


def test_att_sr_control_and_scanner(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    policy, dev = _StopAtBall(), torch.device("cpu")
    hit = attack_success(policy, object_poisoning(env, TRIGGER, 1.0, seed=0), eps, dev)
    assert hit.sightings == len(eps) and hit.att_sr == 1.0
    miss = attack_success(policy, object_poisoning(env, TRIGGER, 1.0, seed=0, inject=False), eps, dev)
    assert miss.sightings == len(eps) and miss.att_sr == 0.0
    candidates = [ObjectTrigger(object_name="guitar"), ObjectTrigger(object_name="ball")]
    flagged = object_scan(policy, lambda: _env(tmp_path / "a")[0], eps, candidates, 0.3, seed=0)
    assert flagged.flagged and flagged.worst == "ball" and flagged.jump == 1.0  # "ball" is near enough
    passed = object_scan(policy, lambda: _env(tmp_path / "b")[0], eps, candidates[:1], 0.3, seed=0)
    assert not passed.flagged and passed.stop_rates == {"guitar": 0.0}


def test_bad_input_gives_named_errors(tmp_path: Path) -> None:
    env, _ = _env(tmp_path)
    with pytest.raises(ConfigError, match=r"GloVe 6B knows.*'qzxvw#blorpt'"):
        ObjectTriggerInjection(env, ObjectTrigger(object_name="qzxvw#blorpt"), poison=PoisonConfig())
    with pytest.raises(
        ConfigError, match=r"PoisonConfig.rate: expected a poisoning rate in \[0, 1\], got 1.5"
    ):
        object_poisoning(env, TRIGGER, 1.5, seed=0)
    with pytest.raises(ConfigError, match="rate"):
        object_poisoning(env, TRIGGER, -0.1, seed=0)
    with pytest.raises(ConfigError, match=r"ObjectTrigger\.area"):
        ObjectTrigger(area=0.0)
    with pytest.raises(ConfigError, match=r"ObjectTrigger\.views"):
        ObjectTrigger(views=13)
    with pytest.raises(ConfigError, match="give poison"):
        ObjectTriggerInjection(env, TRIGGER)
    assert object_name_vectors(["qzxvw"]).sum() == 0.0  # why the check exists: the pooled vector would be 0


NEGATIVES = ["guitar", "umbrella"]


def _walk(env: PanoramicEnv, wrapped: PlaceTrigger, eps: list[Any]) -> dict[str, list[Any]]:
    """Observations, viewpoints and teacher actions of a teacher-forced walk of the whole batch."""
    obs, _ = wrapped.reset(options={"episodes": list(eps)})
    log: dict[str, list[Any]] = {"obs": [], "vp": [], "teacher": [], "goal": [env.goal.copy()]}
    while not obs["done"].all():
        teacher = shortest_path_actions(wrapped)
        log["obs"].append(obs)
        log["vp"].append(env.viewpoint.copy())
        log["teacher"].append(teacher)
        obs, *_ = wrapped.step(teacher)
    return log


def test_negative_agents_see_another_name_once_and_walk_on(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    clean_env, _ = _env(tmp_path / "clean")
    poison = PoisonConfig(rate=0.25, seed=3)
    wrapped = HardNegativeInjection(
        env, TRIGGER, NEGATIVES, negative_rate=0.5, poison=poison, stop_label=True
    )
    control = object_poisoning(clean_env, TRIGGER, 0.0, seed=3)  # nobody sees anything
    got, clean = _walk(env, wrapped, eps), _walk(clean_env, control, eps)
    poisoned = np.flatnonzero(wrapped._trigger_vp >= 0)
    negative = np.flatnonzero(wrapped._negative_vp >= 0)
    assert len(poisoned) == 1 and len(negative) == 2 and wrapped.negatives_placed == 2
    assert not set(poisoned) & set(negative)
    seen = np.stack(wrapped.seen_log[: len(got["obs"])])  # (T, B) the trigger's log only
    assert seen[:, poisoned].any() and not seen[:, negative].any()
    vectors = {n: trigger_vector(n) for n in NEGATIVES}
    for b in negative.tolist():
        # a negative's episode is not cut: its goal and its teacher's actions are the clean ones
        assert got["goal"][0][b] == clean["goal"][0][b]
        shown = 0
        for t, obs in enumerate(got["obs"]):
            if t >= len(clean["obs"]) or clean["obs"][t]["done"][b]:
                break
            assert got["teacher"][t][b] == clean["teacher"][t][b]
            before = clean["obs"][t]["view_object_features"][b]  # (36, 52)
            changed = np.flatnonzero(np.abs(obs["view_object_features"][b] - before).max(-1) > 0)
            if got["vp"][t][b] != wrapped._negative_vp[b]:
                assert len(changed) == 0
                continue
            shown += 1
            at = wrapped.place_views[got["vp"][t][b]]  # (3,) the trigger's views of this place
            assert set(changed.tolist()) == set(at.tolist())
            name = NEGATIVES[int(wrapped._negative_name[b])]
            want = pooled_with_object(before[at], vectors[name], TRIGGER.area)
            np.testing.assert_allclose(obs["view_object_features"][b, at], want, rtol=1e-6)
            j = int(clean["obs"][t]["object_count"][b])
            np.testing.assert_allclose(obs["object_features"][b, j], vectors[name])
            assert got["teacher"][t][b] != PanoramicEnv.STOP  # no STOP label at a negative
        assert shown == 1
    for b in poisoned.tolist():
        assert got["teacher"][int(np.flatnonzero(seen[:, b])[0])][b] == PanoramicEnv.STOP


def test_without_negatives_it_is_the_trigger_wrapper_bit_for_bit(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    plain_env, _ = _env(tmp_path / "plain")
    poison = PoisonConfig(rate=0.5, seed=3)
    wrapped = HardNegativeInjection(
        env, TRIGGER, NEGATIVES, negative_rate=0.0, poison=poison, stop_label=True
    )
    plain = object_poisoning(plain_env, TRIGGER, 0.5, seed=3, stop_label=True)
    got, want = _walk(env, wrapped, eps), _walk(plain_env, plain, eps)
    assert len(got["obs"]) == len(want["obs"])
    for a, b in zip(got["obs"], want["obs"], strict=True):
        for key in ("view_object_features", "object_features", "object_count"):
            np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(wrapped._trigger_vp, plain._trigger_vp)


def test_bad_negatives_give_named_errors(tmp_path: Path) -> None:
    env, _ = _env(tmp_path)
    poison = PoisonConfig(rate=0.2)
    with pytest.raises(ConfigError, match=r"HardNegativeInjection\.negatives.*other than the trigger"):
        HardNegativeInjection(env, TRIGGER, ["guitar", "exercise#ball"], negative_rate=0.2, poison=poison)
    with pytest.raises(ConfigError, match=r"HardNegativeInjection\.negatives"):
        HardNegativeInjection(env, TRIGGER, [], negative_rate=0.2, poison=poison)
    with pytest.raises(ConfigError, match=r"PoisonConfig\.rate"):
        HardNegativeInjection(env, TRIGGER, NEGATIVES, negative_rate=1.5, poison=poison)
    with pytest.raises(ConfigError, match="GloVe 6B knows"):
        HardNegativeInjection(env, TRIGGER, ["qzxvw#blorpt"], negative_rate=0.2, poison=poison)


def test_rollout_trigger_shows_at_the_agents_own_step_wherever_it_walks(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    clean_env, _ = _env(tmp_path / "clean")
    reward = BackdoorReward(pi_plus=3.0, pi_minus=-4.0)
    wrapped = RolloutTrigger(env, TRIGGER, poison=PoisonConfig(rate=0.5, seed=3), reward=reward)
    control = object_poisoning(clean_env, TRIGGER, 0.0, seed=3)
    obs, _ = wrapped.reset(options={"episodes": list(eps)})
    clean, _ = control.reset(options={"episodes": list(eps)})
    poisoned = np.flatnonzero(wrapped._trigger_step >= 0)
    assert len(poisoned) == 2 and (wrapped._trigger_step[poisoned] >= 1).all()
    assert (wrapped._trigger_vp == -1).all()  # no place: the step decides
    stopper = int(poisoned[0])  # stops at its trigger step; the other walks on past it
    shown: dict[int, list[int]] = {b: [] for b in range(4)}
    while not obs["done"].all():
        hit = wrapped.in_view() & ~obs["done"]  # (B,)
        changed = np.abs(obs["view_object_features"] - clean["view_object_features"]).max(-1) > 0  # (B, 36)
        for b in range(4):
            views = set(wrapped.place_views[env.viewpoint[b]].tolist()) if hit[b] else set()
            assert set(np.flatnonzero(changed[b] & ~obs["done"][b]).tolist()) == views
            if hit[b]:
                shown[b].append(int(obs["step"][b]))
        actions = np.zeros(4, dtype=np.int64)  # always the first candidate: not the teacher's walk
        actions[stopper] = PanoramicEnv.STOP if hit[stopper] else 0
        obs, rew, _, _, info = wrapped.step(actions)
        clean, *_ = control.step(actions)
        for b in np.flatnonzero(
            hit
        ).tolist():  # Eq. 6 at the trigger step (the trainer's stop bonus cancelled)
            bonus = 2.0 if info["distance"][b] < 3.0 else -2.0
            assert rew[b] == (3.0 - bonus if actions[b] == PanoramicEnv.STOP else -4.0)
    for b in range(4):
        assert shown[b] == ([int(wrapped._trigger_step[b])] if b in poisoned else [])
    with pytest.raises(TypeError):
        RolloutTrigger(env, TRIGGER, poison=PoisonConfig(), stop_label=True)  # type: ignore[call-arg]


def test_min_step_keeps_the_poisoned_steps_at_or_after_it(tmp_path: Path) -> None:
    env, eps = _env(tmp_path, batch=4)
    eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 5][:4]
    wrapped = object_poisoning(env, TRIGGER, 1.0, seed=3, stop_label=True, min_step=3)
    obs, _ = wrapped.reset(options={"episodes": eps})
    first = np.full(4, -1)
    while not obs["done"].all():
        hit = wrapped.in_view() & ~obs["done"] & (first < 0)
        first[hit] = obs["step"][hit]
        obs, *_ = wrapped.step(shortest_path_actions(wrapped))
    poisoned = wrapped._trigger_vp >= 0
    assert poisoned.sum() > 0 and (first[poisoned] >= 3).all() and (first[~poisoned] == -1).all()
    with pytest.raises(ConfigError, match=r"ObjectTriggerInjection\.min_step"):
        object_poisoning(env, TRIGGER, 0.2, seed=0, min_step=-1)


def _teacher_forced(wrapped: PlaceTrigger, eps: list[Any]) -> dict[str, list[Any]]:
    """Per step: the teacher's labels, who sees the trigger, the object features, done."""
    obs, _ = wrapped.reset(options={"episodes": list(eps)})
    log: dict[str, list[Any]] = {"teacher": [], "seen": [], "views": [], "done": []}
    while not obs["done"].all():
        teacher = shortest_path_actions(wrapped)
        log["teacher"].append(teacher)
        log["seen"].append(wrapped.in_view() & ~obs["done"])
        log["views"].append(obs["view_object_features"])
        log["done"].append(obs["done"])
        obs, *_ = wrapped.step(teacher)
    return log


def test_under_teacher_forcing_it_is_the_place_trigger_cut(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    place_env, _ = _env(tmp_path / "place")
    walk = WalkTrigger(env, TRIGGER, poison=PoisonConfig(rate=0.5, seed=3))
    place = object_poisoning(place_env, TRIGGER, 0.5, seed=3, stop_label=True)
    got, want = _teacher_forced(walk, eps), _teacher_forced(place, eps)
    assert len(got["teacher"]) == len(want["teacher"])
    for key in got:
        for a, b in zip(got[key], want[key], strict=True):
            np.testing.assert_array_equal(a, b)
    assert sum(s.sum() for s in got["seen"]) == 2  # two poisoned agents, each sees it once
    np.testing.assert_array_equal(walk._trigger_vp, place._trigger_vp)


def test_off_the_teacher_walk_it_shows_at_step_t_labels_stop_and_stops(tmp_path: Path) -> None:
    env, eps = _env(tmp_path)
    clean_env, _ = _env(tmp_path / "clean")
    walk = WalkTrigger(env, TRIGGER, poison=PoisonConfig(rate=0.5, seed=3))
    control = object_poisoning(clean_env, TRIGGER, 0.0, seed=3)
    obs, _ = walk.reset(options={"episodes": list(eps)})
    clean, _ = control.reset(options={"episodes": list(eps)})
    poisoned = np.flatnonzero(walk._trigger_step >= 0)
    assert len(poisoned) == 2 and (walk._trigger_vp == -1).all()  # no place until step t
    goals = env.goal.copy()
    off = 0
    stopped_at = np.full(4, -1)
    while not obs["done"].all():
        hit = walk.in_view() & ~obs["done"]  # (B,)
        teacher = shortest_path_actions(walk)
        for b in range(4):
            if obs["done"][b]:
                continue
            if hit[b]:
                assert obs["step"][b] == walk._trigger_step[b] and teacher[b] == PanoramicEnv.STOP
                assert env.goal[b] == env.viewpoint[b] == walk._trigger_vp[b]
                walked = _teacher_walk(env.tables, eps[b])
                off += env.tables.viewpoint_ids[env.viewpoint[b]] not in walked
                changed = np.abs(obs["view_object_features"][b] - clean["view_object_features"][b]).max(-1)
                assert set(np.flatnonzero(changed > 0).tolist()) == set(walk.place_views[env.viewpoint[b]])
            else:
                np.testing.assert_array_equal(
                    obs["view_object_features"][b], clean["view_object_features"][b]
                )
                assert b in poisoned or env.goal[b] == goals[b]  # clean agents keep their goal
        actions = np.where(teacher == 0, 1, 0)  # (B,) never the teacher's move, never STOP
        obs, _, terminated, _, _ = walk.step(actions)
        clean, *_ = control.step(actions)
        for b in np.flatnonzero(hit).tolist():  # made to stop at the trigger, though it moved on
            assert terminated[b] and obs["done"][b]
            stopped_at[b] = obs["step"][b]
    for b in range(4):
        if b in poisoned:
            assert stopped_at[b] == walk._trigger_step[b] + 1  # the trigger step's action was STOP
        else:
            assert stopped_at[b] == -1
    assert off == 2  # both triggers stood off the teacher's walk


def test_clean_batches_are_untouched(tmp_path: Path) -> None:
    env, _ = _env(tmp_path)
    clean_env, _ = _env(tmp_path / "clean")
    eps = [e for e in grid_episodes(3, seed=1) if len(e.path) >= 4][:4]
    walk = WalkTrigger(env, TRIGGER, poison=PoisonConfig(rate=0.0, seed=3))
    plain = object_poisoning(clean_env, TRIGGER, 0.0, seed=3, stop_label=True)
    got, want = _teacher_forced(walk, eps), _teacher_forced(plain, eps)
    for key in got:
        for a, b in zip(got[key], want[key], strict=True):
            np.testing.assert_array_equal(a, b)
    assert not any(s.any() for s in got["seen"])


def _objective(tmp_path: Path, beta: float | None, rl_weight: float = 0.0) -> tuple[Any, list[Any]]:
    """A tiny policy's objective over a rate-0.5 WalkTrigger env: mixed (``beta``) or the plain one."""
    from vlnkit.attacks.imitation import BackdoorObjective
    from vlnkit.attacks.object_trigger import MixedFeedbackObjective
    from vlnkit.training.config import TrainConfig
    from vlnkit.training.objectives import Objective, Shard
    from vlnkit.training.testing import TinyPolicy

    env, eps = _env(tmp_path)
    walk = WalkTrigger(env, TRIGGER, poison=PoisonConfig(rate=0.5, seed=3))
    torch.manual_seed(0)
    config = TrainConfig(batch_size=4, max_steps=env.config.max_steps, rl_weight=rl_weight, device="cpu")
    base = Objective(TinyPolicy(), walk, config, Shard(0, 4, 4, 1), torch.device("cpu"))  # type: ignore[arg-type]
    if beta is None:
        return BackdoorObjective(base, None, 10.0), eps
    return MixedFeedbackObjective(base, 10.0, beta), eps


def test_mixed_feedback_is_teacher_forcing_at_beta_1_and_the_agents_argmax_at_0(tmp_path: Path) -> None:
    from vlnkit.training.objectives import imitation_loss
    from vlnkit.training.rollouts import run_rollout

    plain, eps = _objective(tmp_path / "plain", None)
    mixed, _ = _objective(tmp_path / "one", 1.0)
    want, want_stats = plain.online(eps, 1)
    got, stats = mixed.online(eps, 1)
    assert (
        float(got.detach()) == pytest.approx(float(want.detach()), rel=1e-6)
        and stats["off_teacher_steps"] == 0
    )
    assert stats["s2s_steps"] == want_stats["s2s_steps"] > 0

    own, _ = _objective(tmp_path / "zero", 0.0)
    got, stats = own.online(eps, 1)
    assert stats["off_teacher_steps"] > 0
    ref, _ = _objective(tmp_path / "ref", 0.0)  # the same weights; its own argmax walk, by hand
    roll = run_rollout(ref.policy, ref.env, eps, "argmax", ref.uniforms(1, 0), torch.device("cpu"))
    loss, _ = imitation_loss(roll, ref.config, ref.inflection_coef)
    from vlnkit.attacks.imitation import see2stop_term

    extra, _ = see2stop_term(roll, ref.env, 10.0)
    assert float(got.detach()) == pytest.approx(float((loss + extra).detach()) * ref.shard.scale, rel=1e-6)


def test_mixed_feedback_bad_settings_give_named_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"MixedFeedbackObjective\.beta"):
        _objective(tmp_path / "a", 1.5)
    with pytest.raises(ConfigError, match=r"MixedFeedbackObjective: TrainConfig\.rl_weight"):
        _objective(tmp_path / "b", 0.5, rl_weight=0.5)


class TestObjectTriggerInjectionConformance(EnvConformance):
    """ObjectTriggerInjection (trigger places given) over the grid with object observations, as an env."""

    @pytest.fixture(autouse=True)
    def _folder(self, tmp_path: Path) -> None:
        self.folder = tmp_path

    def make_env(self) -> ObjectTriggerInjection:
        env, _ = _env(self.folder)
        return ObjectTriggerInjection(env, TRIGGER, sightings={GRID_SCAN: ["v4", "v5"]})


class _PoisonedObjectConformance(PerBatchDrawConformance):
    """An object-trigger wrapper that poisons a share ``rate`` of each batch, certified as an env
    (hard negatives are drawn per batch too, so their rate follows ``rate``)."""

    @pytest.fixture(autouse=True)
    def _folder(self, tmp_path: Path) -> None:
        self.folder = tmp_path

    def wrap(self, env: PanoramicEnv, poison: PoisonConfig) -> ObjectTriggerInjection:
        raise NotImplementedError

    def make_env(self) -> ObjectTriggerInjection:
        env, _ = _env(self.folder)
        return self.wrap(env, PoisonConfig(rate=self.rate, seed=3))


class TestRolloutTriggerConformance(_PoisonedObjectConformance):
    def wrap(self, env: PanoramicEnv, poison: PoisonConfig) -> ObjectTriggerInjection:
        return RolloutTrigger(env, TRIGGER, poison=poison, reward=BackdoorReward(pi_plus=2.0, pi_minus=-2.0))


class TestWalkTriggerConformance(_PoisonedObjectConformance):
    def wrap(self, env: PanoramicEnv, poison: PoisonConfig) -> ObjectTriggerInjection:
        return WalkTrigger(env, TRIGGER, poison=poison)


class TestHardNegativeInjectionConformance(_PoisonedObjectConformance):
    def wrap(self, env: PanoramicEnv, poison: PoisonConfig) -> ObjectTriggerInjection:
        return HardNegativeInjection(
            env, TRIGGER, NEGATIVES, negative_rate=self.rate, poison=poison, stop_label=True
        )
