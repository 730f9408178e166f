"""The learned policies (Seq2Seq, follower) against the NavPolicy contract, on a made-up world
with random image features and on real scans with REVERIE object features."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
import torch
from agent_fixtures import TOY_DIM, ToyWorld
from torch.nn import functional as F

from vlnkit.agents.encoders import FeatureConfig, ObjectFeatureObservation
from vlnkit.agents.follower import Follower, FollowerConfig
from vlnkit.agents.policy import NavPolicy
from vlnkit.agents.seq2seq import LOWLEVEL_ACTIONS, Seq2Seq, Seq2SeqConfig
from vlnkit.agents.text import TextConfig, Vocabulary
from vlnkit.datasets.episode import Episode
from vlnkit.envs import BatchedNavEnv, FeatureObservation, LowLevelEnv, ObservationBuilder, PanoramicEnv
from vlnkit.envs import shortest_path_actions as teacher
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes

CPU = torch.device("cpu")
NAMES = ["seq2seq", "follower"]
TOY_FEATURES = FeatureConfig(use_images=True, image_dim=TOY_DIM, angle_repeat=2)
REAL_FEATURES = FeatureConfig(use_objects=True, angle_repeat=4)


def make_policy(name: str, vocab: Vocabulary, features: FeatureConfig, **kw: Any) -> Any:
    """A small policy of the named kind, seeded."""
    torch.manual_seed(0)
    text = TextConfig(vocabulary=vocab.words)
    if name == "seq2seq":
        return Seq2Seq(Seq2SeqConfig(text=text, features=features, hidden_size=32, **kw))
    return Follower(FollowerConfig(text=text, features=features, hidden_size=32, **kw))


def make_env(policy: Any, scenes: Scenes, episodes: list[Episode], builders: list[ObservationBuilder]
             ) -> BatchedNavEnv:
    cls = LowLevelEnv if policy.action_space == "lowlevel" else PanoramicEnv
    return cls(scenes, episodes, batch_size=len(episodes), builders=builders)


def rollout(policy: Any, env: BatchedNavEnv, *, execute_policy_actions: bool = True) -> dict[str, Any]:
    """Teacher-forced rollout: per step the batch, the outputs, the teacher's env and policy actions."""
    obs, _ = env.reset()
    batch = policy.prepare(obs, CPU)
    state = policy.start(batch)
    steps = []
    while not obs["done"].all():
        out = policy.step(batch, state)
        state = out.state
        env_actions = teacher(env)
        target = policy.from_env(env_actions, obs)
        steps.append({"obs": obs, "batch": batch, "out": out, "teacher": env_actions, "target": target})
        obs, *_ = env.step(policy.to_env(target, obs) if execute_policy_actions else env_actions)
        batch = policy.prepare(obs, CPU)
    return {"steps": steps}


def teacher_forced_loss(policy: Any, env: BatchedNavEnv) -> torch.Tensor:
    """Mean cross entropy of the teacher's actions over the running agents' steps."""
    total, count = torch.zeros(()), 0
    for s in rollout(policy, env)["steps"]:
        live = ~s["batch"]["done"]
        total = total + F.cross_entropy(s["out"].logits[live], s["target"][live], reduction="sum")
        count += int(live.sum())
    return total / count


def check_step_shapes(policy: Any, env: BatchedNavEnv) -> None:
    b = env.batch_size
    for s in rollout(policy, env)["steps"]:
        logits, mask = s["out"].logits, s["batch"]["action_mask"]
        width = 6 if policy.action_space == "lowlevel" else s["obs"]["candidate_mask"].shape[1] + 1
        assert logits.shape == mask.shape == (b, width) and logits.dtype == torch.float32
        assert torch.isneginf(logits[~mask]).all() and torch.isfinite(logits[mask]).all()
        assert mask.gather(1, s["target"][:, None]).all()  # the teacher's actions are valid
        assert s["target"].dtype == torch.long and s["target"].shape == (b,)


def test_policies_satisfy_the_protocol(toy_vocab: Vocabulary) -> None:
    for name in NAMES:
        policy: NavPolicy = make_policy(name, toy_vocab, TOY_FEATURES)
        assert policy.name == name and policy.action_space in ("lowlevel", "panoramic")


@pytest.mark.parametrize("name", NAMES)
def test_shapes_and_masks_on_made_up_world_with_images(name: str, toy: ToyWorld,
                                                       toy_vocab: Vocabulary) -> None:
    policy = make_policy(name, toy_vocab, TOY_FEATURES)
    env = make_env(policy, toy.scenes, toy.episodes, [FeatureObservation(toy.store)])
    batch = policy.prepare(env.reset()[0], CPU)
    assert batch["instruction"].shape == batch["instruction_mask"].shape
    assert batch["instruction_length"].tolist() == batch["instruction_mask"].sum(1).tolist()
    key = "view_feature" if name == "seq2seq" else "view_features"
    assert batch[key].shape[-1] == TOY_FEATURES.view_dim
    check_step_shapes(policy, env)


@pytest.mark.realdata
@pytest.mark.parametrize("name", NAMES)
def test_shapes_and_masks_on_real_scans_with_objects(name: str, real_scenes: Scenes,
                                                     real_episodes: list[Episode], real_vocab: Vocabulary,
                                                     real_object_features: ObjectFeatureObservation) -> None:
    policy = make_policy(name, real_vocab, REAL_FEATURES)
    env = make_env(policy, real_scenes, real_episodes[:8], [real_object_features])
    check_step_shapes(policy, env)


def test_seq2seq_masks_forward_and_tilt_limits() -> None:
    mask = Seq2Seq.action_mask(np.array([1, 2, 3]), np.array([1, 0, 2]))
    assert mask.tolist() == [[True, True, True, True, False, True],  # nothing ahead: no forward
                             [True, True, True, False, True, True],  # looking down: no down
                             [True, True, False, True, True, True]]  # looking up: no up


@pytest.mark.realdata
def test_seq2seq_round_trip_of_the_teacher(real_scenes: Scenes, real_episodes: list[Episode],
                                           real_vocab: Vocabulary) -> None:
    policy = make_policy("seq2seq", real_vocab, FeatureConfig())
    env = make_env(policy, real_scenes, real_episodes, [])
    far_moves = 0
    for s in rollout(policy, env, execute_policy_actions=False)["steps"]:
        live, env_actions = ~s["obs"]["done"], s["teacher"]
        back = policy.to_env(s["target"], s["obs"])
        far = live & (env_actions[:, 0] >= 2)  # a move to a navigable index other than 1
        np.testing.assert_array_equal(back[live & ~far], env_actions[live & ~far])
        assert (back[far] == LOWLEVEL_ACTIONS[4]).all()  # forward = (1, 0, 0)
        far_moves += int(far.sum())
    assert far_moves > 0  # the teacher does move to index >= 2 on real scans
    with pytest.raises(ConfigError, match=r"agent 0's action \[1, 1, 0\]"):
        policy.from_env(np.array([[1, 1, 0]]), {})


@pytest.mark.realdata
def test_follower_round_trip_of_the_teacher(real_scenes: Scenes, real_episodes: list[Episode],
                                            real_vocab: Vocabulary) -> None:
    policy = make_policy("follower", real_vocab, FeatureConfig())
    env = make_env(policy, real_scenes, real_episodes, [])
    for s in rollout(policy, env)["steps"]:
        np.testing.assert_array_equal(policy.to_env(s["target"], s["obs"]), s["teacher"])
        k = s["obs"]["candidate_mask"].shape[1]
        assert s["target"][s["teacher"] == -1].eq(k).all()  # STOP is the last slot
    with pytest.raises(ConfigError, match="panoramic actions"):
        policy.from_env(np.array([99]), s["obs"])


@pytest.mark.parametrize("name", NAMES)
def test_previous_action_is_recovered_from_the_observations(name: str, toy: ToyWorld,
                                                            toy_vocab: Vocabulary) -> None:
    policy = make_policy(name, toy_vocab, TOY_FEATURES).eval()  # no feature dropout
    env = make_env(policy, toy.scenes, toy.episodes, [FeatureObservation(toy.store)])
    for before, after in itertools.pairwise(rollout(policy, env)["steps"]):
        went = ~before["batch"]["done"] & (before["target"] != before["out"].logits.shape[1] - 1)  # not STOP
        state = before["out"].state
        if name == "seq2seq":
            prev = policy.previous_actions(after["batch"], state)
            assert prev[went].tolist() == before["target"][went].tolist()
        else:
            prev = policy.previous_features(after["batch"], state)
            chosen = before["batch"]["candidate_features"][went, before["target"][went]]  # (n, Dc)
            torch.testing.assert_close(prev[went], chosen)


def test_follower_heads_and_their_shapes(toy: ToyWorld, toy_vocab: Vocabulary) -> None:
    plain = make_policy("follower", toy_vocab, TOY_FEATURES)
    env = make_env(plain, toy.scenes, toy.episodes, [FeatureObservation(toy.store)])
    out = rollout(plain, env)["steps"][0]["out"]
    assert out.progress is None and out.value is None and out.future_logits is None
    policy = make_policy("follower", toy_vocab, TOY_FEATURES, progress_head=True, value_head=True,
                         future_steps=3)
    s = rollout(policy, env)["steps"][0]
    out, b, a = s["out"], env.batch_size, s["out"].logits.shape[1]
    assert out.progress.shape == (b,) and ((out.progress > 0) & (out.progress < 1)).all()
    assert out.value.shape == (b,)
    assert out.future_logits.shape == (b, 3, a)
    assert torch.isneginf(out.future_logits[~s["batch"]["action_mask"][:, None, :].expand(b, 3, a)]).all()


def test_environmental_dropout_is_one_mask_per_agent_and_episode(toy: ToyWorld,
                                                                 toy_vocab: Vocabulary) -> None:
    policy = make_policy("follower", toy_vocab, TOY_FEATURES, feature_dropout=0.5)
    env = make_env(policy, toy.scenes, toy.episodes, [FeatureObservation(toy.store)])
    batch = policy.prepare(env.reset()[0], CPU)
    policy.train()
    state = policy.start(batch)
    assert state.drop_mask.shape == (len(toy.episodes), 1, TOY_DIM)
    dropped = policy._drop_env(batch["view_features"], state.drop_mask)  # (B, 36, Dv)
    zero = dropped[..., :TOY_DIM] == 0  # (B, 36, C)
    assert zero.any() and (zero == zero[:, :1]).all()  # the same channels for every view of an agent
    torch.testing.assert_close(dropped[..., TOY_DIM:], batch["view_features"][..., TOY_DIM:])  # geometry kept
    assert policy.step(batch, state).state.drop_mask is state.drop_mask  # kept for the episode
    policy.eval()
    assert policy.start(batch).drop_mask is None


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_under_a_seed(name: str, toy: ToyWorld, toy_vocab: Vocabulary) -> None:
    one, two = (make_policy(name, toy_vocab, TOY_FEATURES) for _ in range(2))
    for (k1, v1), (k2, v2) in zip(one.state_dict().items(), two.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2)
    env = make_env(one, toy.scenes, toy.episodes, [FeatureObservation(toy.store)])
    losses = []
    for policy in (one, two):
        policy.train()
        torch.manual_seed(1)
        losses.append(teacher_forced_loss(policy, env))
    assert torch.equal(losses[0], losses[1])


@pytest.mark.realdata
@pytest.mark.parametrize("name", NAMES)
def test_overfits_eight_episodes(name: str, real_scenes: Scenes, real_episodes: list[Episode],
                                 real_vocab: Vocabulary,
                                 real_object_features: ObjectFeatureObservation) -> None:
    policy = make_policy(name, real_vocab, REAL_FEATURES, dropout=0.0)
    env = make_env(policy, real_scenes, real_episodes[:8], [real_object_features])
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    losses = []
    for _ in range(30):
        loss = teacher_forced_loss(policy, env)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.3 * losses[0], losses


def test_seq2seq_value_head_gives_a_critic() -> None:
    import torch

    from vlnkit.agents.seq2seq import Seq2Seq, Seq2SeqConfig
    from vlnkit.agents.text import TextConfig

    torch.manual_seed(0)
    config = Seq2SeqConfig(text=TextConfig(vocabulary=("go", "left")), value_head=True)
    model = Seq2Seq(config)
    assert model.value is not None
    assert Seq2Seq(Seq2SeqConfig(text=TextConfig(vocabulary=("go",)))).value is None
