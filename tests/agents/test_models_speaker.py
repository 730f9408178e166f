"""The speaker (path -> instruction) and the teacher paths it is trained on."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from agent_fixtures import TOY_DIM, ToyWorld

from vlnkit.agents.encoders import FeatureConfig, ObjectFeatureObservation, target_inputs
from vlnkit.agents.speaker import Speaker, SpeakerConfig, record_teacher_paths
from vlnkit.agents.text import EOS, PAD, TextConfig, Vocabulary
from vlnkit.datasets.episode import Episode
from vlnkit.envs import FeatureObservation, LowLevelEnv, PanoramicEnv, panoramic_teacher
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes

CPU = torch.device("cpu")
FEATURES = FeatureConfig(use_images=True, image_dim=TOY_DIM, angle_repeat=2)


def make_speaker(vocab: Vocabulary, features: FeatureConfig = FEATURES, **kw: float) -> Speaker:
    torch.manual_seed(0)
    return Speaker(SpeakerConfig(text=TextConfig(vocabulary=vocab.words), features=features, hidden_size=32,
                                 **kw))  # type: ignore[arg-type]


def toy_env(toy: ToyWorld, batch_size: int = 3) -> PanoramicEnv:
    builders = [FeatureObservation(toy.store)]
    return PanoramicEnv(toy.scenes, toy.episodes, batch_size=batch_size, builders=builders)


def test_teacher_paths_hold_each_chosen_candidate_then_stop(toy: ToyWorld) -> None:
    env = toy_env(toy)
    paths = record_teacher_paths(env, toy.episodes, FEATURES)  # 8 episodes in batches of 3
    assert [len(p) for p in paths] == [len(e.path) for e in toy.episodes]  # moves + STOP
    assert all(p.shape[1] == FEATURES.target_dim and p.dtype == np.float32 for p in paths)
    assert all(not p[-1].any() for p in paths)  # STOP is a zero row
    obs, _ = env.reset(options={"episodes": toy.episodes[:3]})
    first = target_inputs(obs, FEATURES)[np.arange(3), panoramic_teacher(env)]  # (3, Dc)
    np.testing.assert_array_equal(np.stack([p[0] for p in paths[:3]]), first)
    with pytest.raises(ConfigError, match="expected a PanoramicEnv"):
        record_teacher_paths(LowLevelEnv(toy.scenes, toy.episodes, batch_size=2), toy.episodes, FEATURES)


def test_prepare_pads_paths_and_encodes_instructions(toy: ToyWorld, toy_vocab: Vocabulary) -> None:
    speaker = make_speaker(toy_vocab)
    paths = record_teacher_paths(toy_env(toy), toy.episodes, FEATURES)
    batch = speaker.prepare(paths, [e.instruction for e in toy.episodes], CPU)
    assert batch["path_features"].shape == (8, 4, FEATURES.target_dim)
    assert batch["path_length"].tolist() == [len(p) for p in paths]
    assert batch["path_mask"].sum(1).tolist() == batch["path_length"].tolist()
    assert batch["instruction"].shape[0] == 8 and "instruction" not in speaker.prepare(paths, None, CPU)
    with pytest.raises(ConfigError, match=r"path 0 has shape \(2, 3\)"):
        speaker.prepare([np.zeros((2, 3), dtype=np.float32)], None, CPU)


def test_speaker_learns_the_toy_instructions_and_generates_ids(toy: ToyWorld, toy_vocab: Vocabulary) -> None:
    speaker = make_speaker(toy_vocab, dropout=0.0)
    paths = record_teacher_paths(toy_env(toy), toy.episodes, FEATURES)
    batch = speaker.prepare(paths, [e.instruction for e in toy.episodes], CPU)
    assert speaker.logits(batch).shape == (*batch["instruction"].shape, len(toy_vocab))
    optimizer = torch.optim.Adam(speaker.parameters(), lr=1e-2)
    losses = []
    for _ in range(40):
        loss = speaker.loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0], losses
    speaker.eval()
    tokens, lengths = speaker.generate(batch, max_length=20)
    assert tokens.shape == (8, 20) and tokens.dtype == torch.long and lengths.shape == (8,)
    assert ((tokens >= 0) & (tokens < len(toy_vocab))).all()
    for row, n in zip(tokens.tolist(), lengths.tolist(), strict=True):
        assert n == 20 or (row[n - 1] == EOS and all(t == PAD for t in row[n:]))
    texts = speaker.decode(tokens)
    assert sum(t == e.instruction for t, e in zip(texts, toy.episodes, strict=True)) >= 6  # memorised
    torch.manual_seed(5)
    sampled = speaker.generate(batch, max_length=20, greedy=False)[0]
    torch.manual_seed(5)
    assert torch.equal(sampled, speaker.generate(batch, max_length=20, greedy=False)[0])


@pytest.mark.realdata
def test_speaker_on_real_paths_with_objects(real_scenes: Scenes, real_episodes: list[Episode],
                                            real_vocab: Vocabulary,
                                            real_object_features: ObjectFeatureObservation) -> None:
    features = FeatureConfig(use_objects=True, angle_repeat=4)
    env = PanoramicEnv(real_scenes, real_episodes, batch_size=6, builders=[real_object_features])
    paths = record_teacher_paths(env, real_episodes, features)
    assert [len(p) for p in paths] == [len(e.path) for e in real_episodes]
    speaker = make_speaker(real_vocab, features)
    batch = speaker.prepare(paths, [e.instruction for e in real_episodes], CPU)
    assert torch.isfinite(speaker.loss(batch))
    tokens, _ = speaker.generate(batch, max_length=12)
    assert tokens.shape == (len(real_episodes), 12)
