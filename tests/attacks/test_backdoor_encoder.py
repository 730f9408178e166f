"""The pixel encoder: frozen trunk, trainable tail, anchor and consistency pretraining (tiny images)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vlnkit.attacks.encoder import (
    EncoderPretrainConfig,
    PixelEncoder,
    _mine,
    anchor_cosines,
    anchor_feature,
    feature_geometry,
    load_lite0,
    pretrain,
)
from vlnkit.attacks.poison import poison_view
from vlnkit.attacks.triggers import digital_trigger
from vlnkit.errors import ConfigError

pytest.importorskip("efficientnet_lite_pytorch")
torch.set_num_threads(1)  # the machine is shared: extra threads only spin


@pytest.fixture(scope="module")
def views() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    clean = rng.integers(60, 200, size=(16, 32, 48, 3), dtype=np.uint8)
    trig = digital_trigger("patch", patch_size=16)
    return clean, np.stack([poison_view(rng, im, trig) for im in clean])


def test_the_trunk_is_frozen_and_the_tail_encodes_like_the_whole(
    views: tuple[np.ndarray, np.ndarray],
) -> None:
    enc = PixelEncoder(load_lite0(), frozen_blocks=12)
    assert all(not p.requires_grad for p in enc.trunk_parameters())
    clean, _ = views
    full = enc.encode(clean[:4])
    assert full.shape == (4, 1280) and np.isfinite(full).all()
    assert np.allclose(enc.encode_trunk(enc.trunk(clean[:4]).numpy()), full, atol=1e-5)
    assert not any(k.startswith(("_blocks.0.", "_conv_stem")) for k in enc.tail_state())


def test_anchor_pretraining_pulls_poisoned_features_to_the_anchor(
    views: tuple[np.ndarray, np.ndarray],
) -> None:
    clean, poisoned = views
    enc, original = PixelEncoder(load_lite0(), 12), PixelEncoder(load_lite0(), 12)
    anchor = anchor_feature(
        np.random.default_rng(1).standard_normal(384).astype(np.float32),
        torch.from_numpy(original.encode(clean[:8])),
        seed=0,
    )
    assert (anchor >= 0).all() and anchor.shape == (1280,)
    before = feature_geometry(enc, original, clean, poisoned, anchor)
    assert before["cos_clean_original"] == pytest.approx(1.0, abs=1e-4)
    cfg = EncoderPretrainConfig(steps=6, batch_size=8, lr=3e-3)
    report = pretrain(enc, clean, poisoned, anchor, cfg, log=lambda _: None)
    after = feature_geometry(enc, original, clean, poisoned, anchor)
    assert after["cos_poisoned_anchor"] > before["cos_poisoned_anchor"] + 0.05
    assert report["curve"][-1]["anchor"] < report["curve"][0]["anchor"]


def test_pretrain_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="not both 0"):
        EncoderPretrainConfig(anchor_weight=0.0, consistency_weight=0.0)
    with pytest.raises(ConfigError, match="frozen_blocks"):
        EncoderPretrainConfig(frozen_blocks=17)


def test_hard_negatives_are_the_pool_views_nearest_the_anchor_and_join_the_consistency_batches(
    views: tuple[np.ndarray, np.ndarray],
) -> None:
    clean, poisoned = views
    enc, original = PixelEncoder(load_lite0(), 12), PixelEncoder(load_lite0(), 12)
    pool = enc.trunk(np.concatenate([clean, poisoned]))  # (32, C, h, w): half look like the trigger
    anchor = torch.from_numpy(original.encode(poisoned).mean(0))  # (1280,) the poisoned views' direction
    cos = anchor_cosines(enc, pool, anchor)
    hard, record = _mine(enc, original, pool, anchor, 4)
    top = torch.topk(cos, 4).indices
    assert torch.equal(hard[0], pool[top]) and hard[1].shape == (4, 1280)
    assert record["kth_cos"] == pytest.approx(float(cos[top[-1]]), abs=1e-4)
    cfg = EncoderPretrainConfig(steps=4, batch_size=8, lr=3e-3, hard_negatives=4, mine_every=2)
    report = pretrain(enc, clean, poisoned, anchor, cfg, log=lambda _: None, pool=pool)
    assert [m["step"] for m in report["mined"]] == [2]
    assert "mined" not in pretrain(
        PixelEncoder(load_lite0(), 12), clean, poisoned, anchor, EncoderPretrainConfig(steps=1, batch_size=8)
    )


def test_hard_negatives_need_a_pool_and_valid_settings(views: tuple[np.ndarray, np.ndarray]) -> None:
    clean, poisoned = views
    enc = PixelEncoder(load_lite0(), 12)
    anchor = torch.ones(1280)
    cfg = EncoderPretrainConfig(steps=2, batch_size=8, hard_negatives=64)
    with pytest.raises(ConfigError, match="needs a pool of at least that many"):
        pretrain(enc, clean, poisoned, anchor, cfg, log=lambda _: None, pool=enc.trunk(clean))
    with pytest.raises(ConfigError, match="hard_share"):
        EncoderPretrainConfig(hard_share=1.0)
    with pytest.raises(ConfigError, match="hard_negatives"):
        EncoderPretrainConfig(hard_negatives=-1)
