"""Image preprocessing used by the robustness curves: identities, directions and bad names."""

from __future__ import annotations

import numpy as np
import pytest

from vlnkit.attacks.robustness import TRANSFORMS, preprocess
from vlnkit.errors import UnknownNameError


def _images() -> np.ndarray:
    return np.random.default_rng(0).integers(20, 230, size=(2, 8, 8, 3), dtype=np.uint8)


@pytest.mark.parametrize(
    ("name", "identity"), [("brightness", 1.0), ("contrast", 1.0), ("saturation", 1.0), ("hue", 0.0)]
)
def test_each_transform_has_an_identity_and_keeps_the_shape(name: str, identity: float) -> None:
    x = _images()
    out = preprocess(name, x, identity)
    assert out.shape == x.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - x).max() <= 1


def test_transforms_move_pixels_the_expected_way() -> None:
    x = _images()
    assert preprocess("brightness", x, 0.5).mean() < x.mean()
    low = preprocess("saturation", x, 0.0).astype(int)
    assert np.abs(low - low[..., :1]).max() <= 1  # grey: the three channels agree
    assert preprocess("contrast", x, 0.0).std() < 1.0
    assert np.abs(preprocess("hue", x, 120.0).astype(int) - x).mean() > 5
    assert set(TRANSFORMS) == {"hue", "brightness", "contrast", "saturation"}
    with pytest.raises(UnknownNameError, match="saturation"):
        preprocess("saturate", x, 1.0)
