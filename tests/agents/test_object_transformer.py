"""Object tokens in the cross-modal transformer (Ossandón 2023's object transformer) and their aux tasks."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from vlnkit.agents.objects import ObjectModuleConfig
from vlnkit.agents.objects.features import panorama_objects
from vlnkit.agents.objects.tokens import ObjectTokens
from vlnkit.agents.text import TextConfig, Vocabulary
from vlnkit.agents.transformer import TransformerAgent, TransformerConfig
from vlnkit.datasets.episode import Episode
from vlnkit.envs import PanoramicEnv
from vlnkit.envs import shortest_path_actions as teacher
from vlnkit.scenes import Scenes
from vlnkit.scenes.objects import ObjectAnnotations

CPU = torch.device("cpu")
TINY = {"text_init": "scratch", "hidden_size": 32, "heads": 2, "layers": 1, "intermediate_size": 64,
        "text_layers": 1, "dropout": 0.0}


def agent(vocab: Vocabulary, objects: ObjectModuleConfig, **kw: Any) -> TransformerAgent:
    torch.manual_seed(0)
    text = TextConfig(vocabulary=vocab.words, glove_init=False, word_embedding_size=16)
    return TransformerAgent(TransformerConfig(text=text, objects=objects, **{**TINY, **kw}))  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def real_panorama(data_root: Path) -> Any:
    return panorama_objects(ObjectAnnotations(data_root / "reverie" / "BBox"))


def run(policy: TransformerAgent, env: PanoramicEnv) -> list[Any]:
    obs, _ = env.reset()
    batch = policy.prepare(obs, CPU)
    state, outs = policy.start(batch), []
    while not obs["done"].all():
        out = policy.step(batch, state)
        outs.append((batch, out))
        state = out.state
        obs, *_ = env.step(teacher(env))
        batch = policy.prepare(obs, CPU)
    return outs


def test_object_tokens_mask_padding_and_ignore_it() -> None:
    tokens = ObjectTokens(ObjectModuleConfig(enabled=True, max_objects=5, object_weight=0.1), hidden=16)
    batch = {"object_features": torch.randn(2, 5, 50), "object_box": torch.rand(2, 5, 2),
             "object_heading": torch.rand(2, 5), "object_elevation": torch.rand(2, 5),
             "object_category": torch.tensor([[3, 5, 0, 0, 0], [0, 0, 0, 0, 0]]),
             "object_mask": torch.tensor([[True, True, False, False, False], [False] * 5])}
    out, mask = tokens(batch)
    assert out.shape == (2, 2, 16) and mask.tolist() == [[True, True], [False, False]]  # cut to 2 slots
    loss = tokens.aux_loss(out, mask, batch)
    assert loss is not None and loss.shape == (2,) and loss[1] == 0 and loss[0] > 0  # no objects: no loss


@pytest.mark.realdata
@pytest.mark.parametrize("panorama", ["tokens", "keys"])
def test_transformer_with_object_tokens_on_real_scans(panorama: str, real_scenes: Scenes,
                                                      real_episodes: list[Episode], real_vocab: Vocabulary,
                                                      real_panorama: Any) -> None:
    objects = ObjectModuleConfig(enabled=True, max_objects=8, object_weight=0.1)
    policy = agent(real_vocab, objects, panorama=panorama)
    env = PanoramicEnv(real_scenes, real_episodes[:4], batch_size=4, builders=[real_panorama])
    policy.train()
    outs = run(policy, env)
    assert all(o.aux_loss is not None and o.aux_loss.shape == (4,) for _, o in outs)
    for batch, o in outs:
        assert torch.isneginf(o.logits[~batch["action_mask"]]).all()
        assert torch.isfinite(o.logits[batch["action_mask"]]).all()
    loss = sum(o.aux_loss.sum() + o.logits[torch.isfinite(o.logits)].sum() for _, o in outs)
    loss.backward()
    assert policy.object_tokens is not None
    assert policy.object_tokens.reducer.project.weight.grad is not None  # objects reach the loss
    head = policy.object_tokens.objects
    assert head is not None and head.head[0].weight.grad.abs().sum() > 0  # the aux task trains its head


@pytest.mark.realdata
def test_objects_change_the_scores_and_off_means_no_object_parameters(
        real_scenes: Scenes, real_episodes: list[Episode], real_vocab: Vocabulary,
        real_panorama: Any) -> None:
    off = agent(real_vocab, ObjectModuleConfig())
    assert off.object_tokens is None and not any("object" in n for n, _ in off.named_parameters())
    on = agent(real_vocab, ObjectModuleConfig(enabled=True, max_objects=8))
    env = PanoramicEnv(real_scenes, real_episodes[:4], batch_size=4, builders=[real_panorama])
    on.eval()
    obs, _ = env.reset()
    batch = on.prepare(obs, CPU)
    with torch.no_grad():
        scores = on.step(batch, on.start(batch)).logits
        blank = {**batch, "object_mask": torch.zeros_like(batch["object_mask"])}
        blind = on.step(blank, on.start(blank)).logits
    seen = batch["object_mask"].any(1)
    assert seen.any() and not torch.allclose(scores[seen], blind[seen])  # the agent reads its objects


@pytest.mark.realdata
def test_object_pretraining_task_trains_the_object_head(real_scenes: Scenes, real_episodes: list[Episode],
                                                        real_vocab: Vocabulary, real_panorama: Any,
                                                        tmp_path: Path) -> None:
    from vlnkit.errors import ConfigError
    from vlnkit.training.pretrain import PretrainConfig, Pretrainer

    config = PretrainConfig(iterations=30, batch_size=4, mlm_weight=0.0, sap_weight=0.0, obj_weight=1.0,
                            lr=3e-3, checkpoint_every=30, device="cpu", progress_bar=False)
    objects = ObjectModuleConfig(enabled=True, max_objects=8, object_weight=1.0)
    trainer = Pretrainer(config, agent(real_vocab, objects), real_scenes, real_episodes[:4], tmp_path / "run",
                         builders=[real_panorama])
    trainer.fit()
    trainer.close()
    obj = [json.loads(line)["obj"] for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert len(obj) == 30 and np.mean(obj[-5:]) < 0.5 * np.mean(obj[:5]), obj
    blind = Pretrainer(PretrainConfig(iterations=1, batch_size=4, mlm_weight=0.0, sap_weight=0.0,
                                      obj_weight=1.0, device="cpu", progress_bar=False),
                       agent(real_vocab, ObjectModuleConfig(enabled=True)), real_scenes, real_episodes[:4],
                       tmp_path / "blind", builders=[real_panorama])
    with pytest.raises(ConfigError, match="object losses"):
        blind.fit()
    blind.close()
