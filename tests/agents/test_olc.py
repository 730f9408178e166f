"""The OLC module (Ossandón 2023 sec. 4.5) alone and in the follower: switches, aux tasks, augmentation."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import nn

from vlnkit.agents.encoders import FeatureConfig
from vlnkit.agents.follower import Follower, FollowerConfig
from vlnkit.agents.objects import OLC, ObjectModuleConfig, angle_vector, masked_softmax, object_inputs
from vlnkit.agents.objects.augment import swap_same_category
from vlnkit.agents.objects.features import panorama_objects
from vlnkit.agents.text import TextConfig, Vocabulary
from vlnkit.datasets.episode import Episode
from vlnkit.envs import PanoramicEnv
from vlnkit.envs import shortest_path_actions as teacher
from vlnkit.errors import ConfigError
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations

CPU = torch.device("cpu")
SMALL = ObjectModuleConfig(enabled=True, max_objects=6, size=16)


def test_masked_softmax_gives_padding_nothing_and_empty_rows_zeros() -> None:
    scores = torch.tensor([[1.0, 2.0, 50.0], [1.0, 2.0, 3.0]])
    mask = torch.tensor([[True, True, False], [False, False, False]])
    w = masked_softmax(scores, mask)
    assert w[0, 2] == 0 and torch.allclose(w[0].sum(), torch.tensor(1.0)) and w[1].abs().sum() == 0
    assert torch.isfinite(w).all()


def olc_inputs(b: int = 2, n: int = 6, k: int = 3) -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    mask = torch.arange(n)[None, :] < torch.tensor([[4], [0]])  # agent 1 sees no object
    return {"feats": torch.randn(b, n, 50), "box": torch.rand(b, n, 2), "mask": mask,
            "phi_o": angle_vector(torch.rand(b, n) * 6, torch.zeros(b, n)),
            "phi_f": angle_vector(torch.rand(b, k) * 6, torch.zeros(b, k)), "context": torch.randn(b, 32)}


@pytest.mark.parametrize("cohs,attention", [(True, True), (True, False), (False, True), (False, False)])
def test_olc_shapes_weights_and_empty_viewpoints(cohs: bool, attention: bool) -> None:
    config = ObjectModuleConfig(enabled=True, max_objects=6, size=16, heading_similarity=cohs,
                                object_attention=attention, angle_repeat=1)
    olc = OLC(config, context_dim=32)
    x = olc_inputs()
    red = olc.reducer(x["feats"], x["box"], x["phi_o"], x["mask"])  # (B, N, S)
    assert red.shape == (2, 6, 16) and red[~x["mask"]].abs().sum() == 0
    ctx, w = olc.contextualize(red, x["phi_o"], x["phi_f"], x["mask"], x["context"])
    assert ctx.shape == (2, 3, 16) and w.shape == (2, 3, 6)
    assert w[0][:, 4:].abs().sum() == 0 and ctx[1].abs().sum() == 0  # padding; no objects -> zeros
    assert torch.isfinite(ctx).all()
    manual = (w.unsqueeze(-1) * red[:, None]).sum(2)  # the weights say how o_red made the context
    torch.testing.assert_close(ctx, manual)
    assert olc.object_summary(red).shape == (2, 16)


def test_reading_only_the_first_slots_changes_nothing() -> None:
    olc = OLC(ObjectModuleConfig(enabled=True, max_objects=6, size=16, angle_repeat=1), context_dim=32)
    x = olc_inputs()
    red = olc.reducer(x["feats"], x["box"], x["phi_o"], x["mask"])  # (B, 6, S), slots 4.. padding
    torch.testing.assert_close(olc.object_summary(red[:, :4]), olc.object_summary(red))
    ctx, w = olc.contextualize(red, x["phi_o"], x["phi_f"], x["mask"], x["context"])
    cut, w_cut = olc.contextualize(red[:, :4], x["phi_o"][:, :4], x["phi_f"], x["mask"][:, :4], x["context"])
    torch.testing.assert_close(cut, ctx)
    torch.testing.assert_close(w_cut, w[..., :4])


def test_heading_similarity_makes_candidates_differ() -> None:
    olc = OLC(ObjectModuleConfig(enabled=True, max_objects=6, size=16, object_attention=False,
                                 angle_repeat=1), 32)
    x = olc_inputs()
    with torch.no_grad():
        olc.w_gamma.weight.copy_(torch.eye(4) * 5)  # type: ignore[union-attr]
    red = olc.reducer(x["feats"], x["box"], x["phi_o"], x["mask"])
    phi_f = angle_vector(x["phi_o"].new_tensor([[0.0, math.pi]]).expand(2, 2), torch.zeros(2, 2))
    ahead = torch.tensor([[0.0, math.pi, 0.0, math.pi, 0.0, 0.0]]).expand(2, 6)
    phi_o = angle_vector(ahead, torch.zeros(2, 6))
    _, w = olc.contextualize(red, phi_o, phi_f, x["mask"], x["context"])
    assert w[0, 0, 0] > w[0, 0, 1] and w[0, 1, 1] > w[0, 1, 0]  # each candidate favours objects ahead of it


def test_angle_vector_repeats_like_envdrop_and_sharpens_the_heading_similarity() -> None:
    h, e = torch.tensor([[0.3, -2.0]]), torch.tensor([[0.1, 0.0]])
    phi = angle_vector(h, e, 32)  # (1, 2, 128)
    assert phi.shape == (1, 2, 128)
    torch.testing.assert_close(phi[..., 4:8], angle_vector(h, e))  # [sin h, cos h, sin e, cos e] x 32
    config = ObjectModuleConfig(enabled=True, max_objects=6, size=16)  # default: 32 repeats, as the thesis
    olc = OLC(config, 32)
    assert config.angle_repeat == 32 and olc.w_gamma is not None and olc.w_gamma.weight.shape == (128, 128)
    assert olc.reducer.reduce.in_features == 16 + 128

    def spread(repeat: int) -> float:  # std of the initial similarity scores over random angle pairs
        torch.manual_seed(0)
        w = nn.Linear(4 * repeat, 4 * repeat, bias=False)
        a, b = angle_vector(torch.rand(500) * 6, torch.zeros(500), repeat), angle_vector(
            torch.rand(500) * 6, torch.zeros(500), repeat)
        return float((w(a) * b).sum(-1).std().detach())

    assert spread(32) > 3 * spread(1)  # the repeated encoding starts far from uniform weights
    with pytest.raises(ConfigError, match="angle_repeat"):
        ObjectModuleConfig(angle_repeat=0)


def test_summary_needs_its_switch_and_config_is_validated() -> None:
    olc = OLC(ObjectModuleConfig(enabled=True, summary=False), 8)
    with pytest.raises(RuntimeError, match="summary"):
        olc.object_summary(torch.zeros(1, 32, 256))
    with pytest.raises(ConfigError, match="augment"):
        ObjectModuleConfig(augment=1.5)
    with pytest.raises(ConfigError, match="object_weight"):
        ObjectModuleConfig(object_weight=-0.1)


def test_object_inputs_cut_pad_and_name_the_missing_builder() -> None:
    import numpy as np

    obs = {"object_features": np.ones((1, 3, 50), np.float32), "object_size": np.ones((1, 3, 2), np.float32),
           "object_heading": np.ones((1, 3), np.float32), "object_elevation": np.ones((1, 3), np.float32),
           "object_category": np.ones((1, 3), np.int64), "object_count": np.array([3])}
    out = object_inputs(obs, ObjectModuleConfig(max_objects=5))
    assert out["object_features"].shape == (1, 5, 50) and out["object_mask"].tolist() == [[1, 1, 1, 0, 0]]
    assert object_inputs(obs, ObjectModuleConfig(max_objects=2))["object_mask"].tolist() == [[1, 1]]
    with pytest.raises(ConfigError, match="feature_dim"):
        object_inputs(obs, ObjectModuleConfig(feature_dim=300))
    with pytest.raises(ConfigError, match="PanoramaObjectObservation"):
        object_inputs({}, ObjectModuleConfig())


def test_augmentation_swaps_within_categories_only() -> None:
    feats = torch.arange(2 * 4, dtype=torch.float32).view(2, 4, 1).expand(2, 4, 3).contiguous()
    category = torch.tensor([[3, 5, 3, 0], [5, 3, 7, 0]])
    mask = torch.tensor([[True, True, True, False], [True, True, True, False]])
    gen = torch.Generator().manual_seed(0)
    out = swap_same_category(feats, category, mask, 1.0, gen)
    src = out[..., 0].long().flatten()
    assert (category.flatten()[src] == category.flatten()).all()  # same category every time
    assert out[1, 2, 0] == feats[1, 2, 0] and out[0, 3, 0] == feats[0, 3, 0]  # alone in its class; padding
    assert torch.equal(swap_same_category(feats, category, mask, 0.0), feats)


# ------------------------------------------------------------------ inside the follower (real scans)


def follower(vocab: Vocabulary, objects: ObjectModuleConfig) -> Follower:
    torch.manual_seed(0)
    return Follower(FollowerConfig(text=TextConfig(vocabulary=vocab.words), hidden_size=32,
                                   features=FeatureConfig(angle_repeat=2), objects=objects))


@pytest.fixture(scope="module")
def real_panorama(data_root: Path) -> Any:
    return panorama_objects(ObjectAnnotations(data_root / "reverie" / "BBox"))


def teacher_rollout(policy: Follower, env: PanoramicEnv) -> list[Any]:
    obs, _ = env.reset()
    batch = policy.prepare(obs, CPU)
    state, outs = policy.start(batch), []
    while not obs["done"].all():
        out = policy.step(batch, state)
        outs.append(out)
        state = out.state
        obs, *_ = env.step(teacher(env))
        batch = policy.prepare(obs, CPU)
    return outs


@pytest.mark.realdata
@pytest.mark.parametrize("summary", [True, False])
def test_follower_with_olc_on_real_scans(summary: bool, real_scenes: Scenes, real_episodes: list[Episode],
                                         real_vocab: Vocabulary, real_panorama: Any) -> None:
    objects = ObjectModuleConfig(enabled=True, max_objects=8, size=16, summary=summary, object_weight=0.1)
    policy = follower(real_vocab, objects)
    base = follower(real_vocab, ObjectModuleConfig())
    extra = 16 if summary else 0
    assert policy.lstm.input_size == base.lstm.input_size + extra
    assert policy.key.in_features == base.key.in_features + 16
    env = PanoramicEnv(real_scenes, real_episodes[:4], batch_size=4, builders=[real_panorama])
    policy.train()
    outs = teacher_rollout(policy, env)
    w = outs[0].state.object_weights
    assert w.shape[0] == 4 and w.shape[2] == 8
    assert all(o.aux_loss is not None and o.aux_loss.shape == (4,) for o in outs)
    loss = sum(o.aux_loss.sum() + o.logits[torch.isfinite(o.logits)].sum() for o in outs)
    loss.backward()
    grads = {n: p.grad for n, p in policy.named_parameters() if n.startswith("olc.")}
    assert grads and all(g is not None and torch.isfinite(g).all() for g in grads.values())
    assert grads["olc.objects.head.0.weight"].abs().sum() > 0  # the aux task trains its head
    policy.eval()
    assert all(o.aux_loss is None for o in teacher_rollout(policy, env))  # no aux loss at evaluation


@pytest.mark.realdata
def test_follower_with_olc_overfits_eight_episodes(real_scenes: Scenes, real_episodes: list[Episode],
                                                   real_vocab: Vocabulary, real_panorama: Any) -> None:
    policy = follower(real_vocab, ObjectModuleConfig(enabled=True, max_objects=8, size=16))
    env = PanoramicEnv(real_scenes, real_episodes[:8], batch_size=8, builders=[real_panorama])
    policy.train()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    losses = []
    for _ in range(25):
        obs, _ = env.reset()
        batch = policy.prepare(obs, CPU)
        state, total, count = policy.start(batch), torch.zeros(()), 0
        while not obs["done"].all():
            out = policy.step(batch, state)
            state = out.state
            target = policy.from_env(teacher(env), obs)
            live = ~batch["done"]
            total = total + torch.nn.functional.cross_entropy(out.logits[live], target[live], reduction="sum")
            count += int(live.sum())
            obs, *_ = env.step(policy.to_env(target, obs))
            batch = policy.prepare(obs, CPU)
        loss = total / count
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    # the mean of the last five (the 128-d orientation's similarity moves fast at lr 1e-2, so single
    # steps are noisy): ~0.39 of the first loss with the default encoding, ~0.27 with 4-d angles
    assert sum(losses[-5:]) / 5 < 0.45 * losses[0], losses


def test_a_batch_where_no_agent_sees_an_object_gives_zero_contexts() -> None:
    from vlnkit.agents.objects.recurrent import RecurrentOLC

    module = RecurrentOLC(ObjectModuleConfig(enabled=True, max_objects=4, size=8, object_weight=0.1), 16)
    b, k = 3, 2
    batch = {"object_mask": torch.zeros(b, 4, dtype=torch.bool), "object_category": torch.zeros(b, 4).long(),
             "object_features": torch.zeros(b, 4, 50), "object_box": torch.zeros(b, 4, 2),
             "object_heading": torch.zeros(b, 4), "object_elevation": torch.zeros(b, 4),
             "candidate_rel_heading": torch.rand(b, k), "candidate_rel_elevation": torch.zeros(b, k)}
    objs = module.reduce(batch)
    assert objs.red.shape == (b, 1, 8) and not objs.red.any()  # one (padding) slot is read
    context, weights = module.candidates(objs, batch, torch.randn(b, 16))
    assert context.shape == (b, k, 8) and not context.any()
    assert weights.shape == (b, k, 4) and not weights.any()
    aux = module.aux_loss(objs, batch)
    assert aux is not None and torch.isfinite(aux).all() and not aux.any()  # nothing to classify


# ------------------------------------------------------------------ zero-initialised object paths


def synthetic_batch(policy: Follower, b: int = 3, k: int = 4, n: int = 6) -> dict[str, torch.Tensor]:
    """One step's follower batch with objects (agent 1 sees none), made up; no data files."""
    g = torch.Generator().manual_seed(1)
    f, length = policy.config.features, 5
    return {"instruction": torch.randint(1, len(policy.vocab.words), (b, length), generator=g),
            "instruction_length": torch.tensor([5, 3, 4]), "instruction_mask": torch.arange(length)[None] <
            torch.tensor([[5], [3], [4]]), "view_features": torch.randn(b, 36, f.view_dim, generator=g),
            "candidate_features": torch.randn(b, k, f.target_dim, generator=g),
            "candidate_viewpoint": torch.arange(k).repeat(b, 1), "action_mask": torch.ones(b, k + 1).bool(),
            "viewpoint": torch.full((b,), -1), "step": torch.zeros(b).long(), "done": torch.zeros(b).bool(),
            "object_features": torch.randn(b, n, 50, generator=g),
            "object_box": torch.rand(b, n, 2, generator=g),
            "object_heading": 6 * torch.rand(b, n, generator=g), "object_elevation": torch.zeros(b, n),
            "object_category": torch.randint(0, 41, (b, n), generator=g),
            "object_mask": torch.arange(n)[None] < torch.tensor([[3], [0], [6]]),
            "candidate_rel_heading": 6 * torch.rand(b, k, generator=g),
            "candidate_rel_elevation": torch.zeros(b, k)}


def small_follower(objects: ObjectModuleConfig, seed: int) -> Follower:
    vocab = Vocabulary.build(["walk past the round table and chairs", "stop at the door"], min_count=1)
    torch.manual_seed(seed)
    return Follower(FollowerConfig(text=TextConfig(vocabulary=vocab.words, glove_init=False), hidden_size=16,
                                   features=FeatureConfig(angle_repeat=2), objects=objects))


def copy_shared_weights(source: Follower, target: Follower) -> None:
    """``source``'s weights into ``target``: same-shaped ones whole, wider inputs into their first columns."""
    theirs = dict(target.named_parameters())
    with torch.no_grad():
        for name, p in source.named_parameters():
            theirs[name][:, : p.shape[1]].copy_(p) if theirs[name].shape != p.shape else theirs[name].copy_(p)


@pytest.mark.parametrize("summary", [True, False])
def test_zero_init_olc_starts_with_the_followers_logits_and_then_learns(summary: bool) -> None:
    base = small_follower(ObjectModuleConfig(), seed=0)
    olcs = {zero: small_follower(ObjectModuleConfig(enabled=True, max_objects=6, size=8, summary=summary,
                                                    zero_init=zero), seed=1) for zero in (True, False)}
    batch = synthetic_batch(base)
    base.eval()
    want = base.step(batch, base.start(batch)).logits  # (B, K+1)
    for zero, policy in olcs.items():
        copy_shared_weights(base, policy)
        policy.eval()
        got = policy.step(batch, policy.start(batch)).logits
        assert torch.allclose(got, want, atol=1e-6) == zero  # the plain concat starts elsewhere
    policy = olcs[True]
    policy.train()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    for _ in range(2):  # the first step moves the object columns, the second the OLC behind them
        out = policy.step(batch, policy.start(batch))
        loss = torch.nn.functional.cross_entropy(out.logits, torch.tensor([0, 1, 4]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert policy.key.weight[:, -8:].abs().sum() > 0
    if summary:  # without it the LSTM reads no objects (its last columns are the views')
        assert policy.lstm.weight_ih[:, -8:].abs().sum() > 0
    else:
        assert policy.lstm.input_size == base.lstm.input_size
    assert policy.olc is not None and policy.olc.olc.reducer.reduce.weight.grad.abs().sum() > 0  # type: ignore[union-attr]
