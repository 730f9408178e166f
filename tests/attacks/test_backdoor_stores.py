"""Triggered stores: which views of a place the attach operation changes, and their features."""

from __future__ import annotations

import numpy as np
import pytest

from vlnkit.attacks.stores import attached_views, place_views, triggered_features
from vlnkit.attacks.triggers import Trigger, patch_image
from vlnkit.errors import ConfigError


class _MeanEncoder:
    """Stand-in encoder: a view's feature is its mean pixel value per channel."""

    def encode(self, images: np.ndarray) -> np.ndarray:
        return images.reshape(len(images), -1, 3).mean(axis=1).astype(np.float32)  # (N, 3)


def _images(n: int = 3) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {f"scan_vp{i:02d}": rng.integers(60, 200, (36, 24, 32, 3), dtype=np.uint8) for i in range(n)}


def test_place_views_are_the_centre_its_row_neighbours_then_the_views_below() -> None:
    assert place_views(12, 1) == (12,)
    assert place_views(12, 3) == (12, 13, 23)  # the heading wraps inside the middle row
    assert place_views(23, 3) == (23, 12, 22)
    assert place_views(17, 6) == (17, 18, 16, 5, 6, 4)
    with pytest.raises(ConfigError, match="middle row"):
        place_views(3, 1)
    with pytest.raises(ConfigError, match=r"count must be in \[1, 6\]"):
        place_views(12, 7)


def test_one_view_draws_are_the_single_view_generator_s() -> None:
    trig = Trigger("patch", (patch_image(8),))
    one = attached_views(_images(), trig, seed=4)
    three = attached_views(_images(), trig, seed=4, views=3)
    for k in one:
        assert len(one[k][0]) == 1 and one[k][1].shape == (1, 24, 32, 3)
        assert three[k][0][0] == one[k][0][0]  # same centre view
        np.testing.assert_array_equal(three[k][1][0], one[k][1][0])  # same first draw


def test_several_views_each_get_the_trigger_and_only_they_change() -> None:
    images = _images()
    trig = Trigger("patch", (patch_image(8),))
    attached = attached_views(images, trig, seed=1, views=4)
    enc = _MeanEncoder()
    clean = {k: enc.encode(v) for k, v in images.items()}
    feats = triggered_features(enc, clean, attached)  # type: ignore[arg-type]
    for k, (views, ims) in attached.items():
        assert views == place_views(views[0], 4) and ims.shape == (4, 24, 32, 3)
        for v, im in zip(views, ims, strict=True):
            assert (im != images[k][v]).any()  # the patch is in each chosen view
        changed = np.flatnonzero((feats[k] != clean[k]).any(axis=1))
        assert sorted(changed.tolist()) == sorted(views)
        np.testing.assert_allclose(feats[k][list(views)], enc.encode(ims), rtol=1e-6)
