"""Safe loading (safetensors + recorded SHA-256), fine-pruning masks and the progress guard."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from vlnkit.agents.policy import StepOutput
from vlnkit.defenses.loading import (
    HashMismatchError,
    check_digest,
    load_tensors,
    recorded_digest,
    save_tensors,
    sha256_file,
)
from vlnkit.defenses.mitigate import masked_features, prune_mask
from vlnkit.defenses.runtime import ProgressGuard
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.training.testing import TinyPolicy


def test_save_records_the_digest_and_load_checks_it(tmp_path: Path) -> None:
    f = tmp_path / "enc.safetensors"
    digest = save_tensors(f, {"w": torch.arange(6.0).view(2, 3)}, {"encoder": "x"})
    assert digest == sha256_file(f) == recorded_digest(f)
    assert torch.equal(load_tensors(f, digest)["w"], torch.arange(6.0).view(2, 3))


def test_a_changed_model_file_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "enc.safetensors"
    digest = save_tensors(f, {"w": torch.zeros(4)})
    save_tensors(f, {"w": torch.ones(4)})  # replaced (a new record is written beside it)
    with pytest.raises(HashMismatchError, match="does not match the recorded"):
        load_tensors(f, digest)
    with pytest.raises(DataFormatError, match="64-hex-digit"):
        check_digest(f, "abc")


def test_pickle_files_and_missing_records_are_refused(tmp_path: Path) -> None:
    pt = tmp_path / "model.pt"
    pt.write_bytes(b"not loaded")
    with pytest.raises(DataFormatError, match="pickle"):
        check_digest(pt, "0" * 64)
    bare = tmp_path / "bare.safetensors"
    bare.write_bytes(b"x")
    with pytest.raises(DataFormatError, match="no recorded SHA-256"):
        recorded_digest(bare)
    with pytest.raises(DataFormatError, match="not found"):
        check_digest(tmp_path / "none.safetensors", "0" * 64)


def test_prune_mask_drops_the_least_active_channels() -> None:
    feats = {
        "a": np.tile(np.array([0.0, 5.0, 1.0, 3.0], np.float32), (36, 1)),
        "b": np.tile(np.array([0.1, 4.0, 2.0, 3.0], np.float32), (36, 1)),
    }
    keep = prune_mask(feats, 0.5)
    assert keep.tolist() == [False, True, False, True]
    out = masked_features(feats, keep)
    assert (out["a"][:, 0] == 0).all() and (out["a"][:, 1] == 5).all()
    with pytest.raises(ConfigError, match=r"\[0, 1\)"):
        prune_mask(feats, 1.0)


class _Scripted(TinyPolicy):
    """Always prefers STOP, with a fixed progress estimate."""

    def __init__(self, progress: float) -> None:
        super().__init__()
        self.p = progress

    def step(self, batch: dict[str, Any], state: torch.Tensor) -> StepOutput:
        out = super().step(batch, state)
        logits = torch.where(torch.isfinite(out.logits), torch.zeros_like(out.logits), out.logits)
        logits[:, 0] = 1.0
        logits[:, -1] = 3.0
        return StepOutput(logits=logits, state=out.state, progress=torch.full((logits.shape[0],), self.p))


def _batch(policy: TinyPolicy) -> dict[str, Any]:
    obs = {
        "instructions": ["go", "go"],
        "candidate_rel_heading": np.zeros((2, 2)),
        "candidate_rel_elevation": np.zeros((2, 2)),
        "candidate_distance": np.ones((2, 2)),
        "candidate_viewpoint": np.array([[1, 2], [3, -1]]),
        "candidate_mask": np.array([[1, 1], [1, 0]], bool),
    }
    return policy.prepare(obs, torch.device("cpu"))


def test_the_progress_guard_vetoes_low_progress_stops_only() -> None:
    low = ProgressGuard(_Scripted(0.2), stop_index=-1, threshold=0.5)
    batch = _batch(low.policy)
    out = low.step(batch, low.start(batch))
    assert (out.logits.argmax(-1) != out.logits.shape[-1] - 1).all() and low.log.flagged == 2
    high = ProgressGuard(_Scripted(0.9), stop_index=-1, threshold=0.5)
    out = high.step(batch, high.start(batch))
    assert (out.logits.argmax(-1) == out.logits.shape[-1] - 1).all() and high.log.flagged == 0
    with pytest.raises(ConfigError, match=r"\(0, 1\)"):
        ProgressGuard(_Scripted(0.5), stop_index=-1, threshold=1.5)
