"""Safe model loading: safetensors only, checked against a SHA-256 recorded when the model was trusted.

A checkpoint folder's own ``manifest.json`` catches corruption, but whoever ships a model also
ships that manifest. Here the hash comes from the user (``expected_sha256``, e.g. recorded with
:func:`record_digest` when the model was vetted); the weights are read only if the file hashes
to it, and only from safetensors (no pickle: ``.pt``/``.pth``/``.bin``/``.pkl`` are refused).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from vlnkit.errors import DataFormatError, VlnkitError
from vlnkit.io import read_json, write_json

PICKLE_SUFFIXES = (".pt", ".pth", ".bin", ".pkl", ".ckpt")


class HashMismatchError(VlnkitError, ValueError):
    """A model file whose SHA-256 is not the recorded one."""


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def model_file(path: str | Path) -> Path:
    """The safetensors file of a model: the file itself, or a checkpoint folder's model.safetensors."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.safetensors"
    if path.suffix in PICKLE_SUFFIXES:
        raise DataFormatError(
            "refusing a pickle-based model file (it can run code when loaded); convert it to safetensors",
            path=path,
        )
    if path.suffix != ".safetensors":
        raise DataFormatError("expected a .safetensors file or a checkpoint folder holding one", path=path)
    if not path.is_file():
        raise DataFormatError("model file not found", path=path)
    return path


def check_digest(path: str | Path, expected_sha256: str) -> Path:
    """The model's safetensors file if it hashes to ``expected_sha256``, else HashMismatchError."""
    file = model_file(path)
    want = expected_sha256.strip().lower()
    if len(want) != 64 or any(c not in "0123456789abcdef" for c in want):
        raise DataFormatError(
            f"expected a 64-hex-digit SHA-256, got {expected_sha256!r}", path=file, field="sha256"
        )
    got = sha256_file(file)
    if got != want:
        raise HashMismatchError(
            f"{file}: SHA-256 {got} does not match the recorded {want}; "
            "the model was changed since it was recorded (do not load it)"
        )
    return file


def save_tensors(
    path: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any] | None = None
) -> str:
    """Write tensors as safetensors (atomically) and a ``.sha256.json`` record beside; the SHA-256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp))
    tmp.replace(path)
    digest = sha256_file(path)
    record_digest(path, digest, meta)
    return digest


def record_digest(path: str | Path, digest: str | None = None, meta: dict[str, Any] | None = None) -> Path:
    """Record a model file's SHA-256 (and metadata) in ``<file>.sha256.json``; the record's path."""
    file = model_file(path)
    record = file.with_name(file.name + ".sha256.json")
    write_json(record, {"file": file.name, "sha256": digest or sha256_file(file), **(meta or {})}, indent=1)
    return record


def recorded_digest(path: str | Path) -> str:
    """The SHA-256 recorded for a model file by :func:`record_digest`."""
    file = model_file(path)
    record = file.with_name(file.name + ".sha256.json")
    if not record.is_file():
        raise DataFormatError(
            "no recorded SHA-256 for this model (record it when you vet the model)", path=record
        )
    data = read_json(record)
    if not isinstance(data, dict) or not isinstance(data.get("sha256"), str):
        raise DataFormatError("expected an object with a 'sha256' string", path=record, field="sha256")
    return str(data["sha256"])


def load_tensors(path: str | Path, expected_sha256: str) -> dict[str, torch.Tensor]:
    """A safetensors file's tensors, only if it hashes to ``expected_sha256``."""
    file = check_digest(path, expected_sha256)
    try:
        return load_file(str(file))
    except (SafetensorError, OSError, ValueError) as err:
        raise DataFormatError(f"not a readable safetensors file: {err}", path=file) from None


def safe_load_policy(checkpoint: str | Path, expected_sha256: str) -> Any:
    """The policy of a checkpoint folder whose model.safetensors hashes to ``expected_sha256``."""
    from vlnkit.training.agents import load_policy

    check_digest(checkpoint, expected_sha256)
    policy, _ = load_policy(Path(checkpoint))
    return policy
