"""The one EfficientNet-Lite0 loader and its input normalisation."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from vlnkit import pretrained
from vlnkit.errors import ConfigError


def test_imagenet_input_scales_and_normalises_per_channel() -> None:
    images = np.zeros((2, 4, 5, 3), dtype=np.uint8)
    images[1] = 255
    x = pretrained.imagenet_input(images)
    assert x.shape == (2, 3, 4, 5) and x.dtype == torch.float32
    mean, std = np.array(pretrained.IMAGENET_MEAN), np.array(pretrained.IMAGENET_STD)
    np.testing.assert_allclose(x[0, :, 0, 0].numpy(), -mean / std, rtol=1e-6)
    np.testing.assert_allclose(x[1, :, 3, 4].numpy(), (1 - mean) / std, rtol=1e-6)


def test_a_missing_package_names_the_purpose_and_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "efficientnet_lite_pytorch", None)  # None: importing it raises
    with pytest.raises(ConfigError, match=r"the test encoder needs .*efficientnet_lite_pytorch.*features"):
        pretrained.efficientnet_lite0("the test encoder")


def test_the_loaded_model_is_in_eval_mode_and_gives_1280_channels() -> None:
    pytest.importorskip("efficientnet_lite_pytorch", reason="needs the features extra")
    model = pretrained.efficientnet_lite0("test")
    assert not model.training
    with torch.inference_mode():
        fmap = model.extract_features(pretrained.imagenet_input(np.zeros((1, 64, 64, 3), np.uint8)))
    assert fmap.shape == (1, 1280, 2, 2)
