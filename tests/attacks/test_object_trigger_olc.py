"""The object trigger reaches the follower's per-object module (OLC) as an object of its own."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from vlnkit.agents.encoders import FeatureConfig, ObjectFeatureObservation
from vlnkit.agents.follower import Follower, FollowerConfig
from vlnkit.agents.objects import ObjectModuleConfig
from vlnkit.agents.objects.features import panorama_objects
from vlnkit.agents.text import TextConfig, Vocabulary
from vlnkit.attacks.object_trigger import ObjectTrigger, ObjectTriggerInjection, trigger_vector
from vlnkit.envs import PanoramicEnv, shortest_path_actions
from vlnkit.envs.core import ObservationBuilder
from vlnkit.scenes.objects import ObjectAnnotations
from vlnkit.training.testing import GRID_SCAN, grid_episodes, grid_scenes

TRIGGER = ObjectTrigger(object_name="exercise#ball", area=0.06, views=3, row=0, seed=2)
CAP = 32  # the builder's and the module's objects per place (PanoramaObjectObservation, max_objects)
NAMES = ("chair", "lamp", "table", "plant", "door", "window", "sofa", "mirror")


def _bbox(tmp_path: Path) -> Path:
    """v0 holds 40 objects (more than CAP: a full place), v1..v8 a chair and a lamp."""
    folder = tmp_path / "BBox"
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(9):
        n = 40 if i == 0 else 2
        objs = {
            str(k): {"name": NAMES[k % len(NAMES)], "visible_pos": [k % 36], "bbox2d": [[0, 0, 20 + k, 30]]}
            for k in range(n)
        }
        (folder / f"{GRID_SCAN}_v{i}.json").write_text(json.dumps({f"v{i}": objs}))
    return folder


def _env(tmp_path: Path) -> tuple[PanoramicEnv, list[Any]]:
    annotations = ObjectAnnotations(_bbox(tmp_path))
    builders: list[ObservationBuilder] = [
        ObjectFeatureObservation(annotations),
        panorama_objects(annotations, max_objects=CAP),
    ]
    eps = [e for e in grid_episodes(3, seed=1) if e.path[0] == "v0" or "v0" in e.path][:4]
    return PanoramicEnv(grid_scenes(tmp_path), eps, batch_size=4, builders=builders), eps


def _follower(eps: list[Any], *, pooled: bool) -> Follower:
    vocab = Vocabulary.build([e.instruction for e in eps], min_count=1)
    torch.manual_seed(0)
    objects = ObjectModuleConfig(enabled=True, max_objects=CAP, size=8)  # random init: the path is live
    features = FeatureConfig(angle_repeat=2, use_objects=pooled)
    config = FollowerConfig(
        text=TextConfig(vocabulary=vocab.words, glove_init=False),
        hidden_size=16,
        features=features,
        objects=objects,
    )
    return Follower(config).eval()


def _wrapped(tmp_path: Path, inject: bool) -> tuple[ObjectTriggerInjection, list[Any]]:
    env, eps = _env(tmp_path)
    everywhere = {GRID_SCAN: [f"v{i}" for i in range(9)]}  # every place shows the trigger
    return ObjectTriggerInjection(env, TRIGGER, sightings=everywhere, inject=inject), eps


def test_the_module_reads_the_trigger_as_one_more_object_even_at_a_full_place(tmp_path: Path) -> None:
    wrapped, eps = _wrapped(tmp_path / "hit", inject=True)
    control, _ = _wrapped(tmp_path / "ctl", inject=False)
    policy, cpu = _follower(eps, pooled=True), torch.device("cpu")
    ball = torch.from_numpy(trigger_vector(TRIGGER.object_name))  # (50,)
    obs, _ = wrapped.reset(options={"episodes": eps})
    clean, _ = control.reset(options={"episodes": eps})
    full = 0
    while not obs["done"].all():
        got, want = policy.prepare(obs, cpu), policy.prepare(clean, cpu)
        for b in range(4):
            n = int(want["object_mask"][b].sum())  # the annotated objects the module reads
            mask, feats = got["object_mask"][b], got["object_features"][b]  # (N,), (N, 50)
            is_ball = torch.isclose(feats, ball.expand_as(feats), atol=1e-6).all(-1) & mask  # (N,)
            assert int(is_ball.sum()) == 1  # its own slot, read by the module
            assert int(mask.sum()) == min(n + 1, CAP)
            kept = min(n, CAP - 1)  # at a full place the smallest box gives its slot up
            assert torch.equal(feats[:kept], want["object_features"][b, :kept])
            assert torch.equal(got["object_mask"][b, :kept], want["object_mask"][b, :kept])
            full += n == CAP
        obs, *_ = wrapped.step(shortest_path_actions(wrapped))
        clean, *_ = control.step(shortest_path_actions(control))
    assert full > 0  # a full place (v0) was met


def test_the_trigger_changes_the_logits_through_the_object_module_alone(tmp_path: Path) -> None:
    wrapped, eps = _wrapped(tmp_path / "hit", inject=True)
    control, _ = _wrapped(tmp_path / "ctl", inject=False)
    policy, cpu = _follower(eps, pooled=False), torch.device("cpu")  # no pooled view vectors
    obs, _ = wrapped.reset(options={"episodes": eps})
    clean, _ = control.reset(options={"episodes": eps})
    with torch.no_grad():
        got, want = policy.prepare(obs, cpu), policy.prepare(clean, cpu)
        assert torch.equal(got["view_features"], want["view_features"])  # nothing else carries it
        logits = policy.step(got, policy.start(got)).logits  # (B, K + 1)
        base = policy.step(want, policy.start(want)).logits
    valid = got["action_mask"]  # (B, K + 1) padding scores are -inf in both
    moved = ((logits - base).abs() * valid).nan_to_num(0.0).amax(-1)  # (B,)
    assert (moved > 1e-6).all()  # every agent's scores move
