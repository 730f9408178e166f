"""Evaluation-time settings of a trained VIM-Net checkpoint: a copy with self-tuning / lambda changed.

``vlnkit eval`` builds the agent from the checkpoint's ``model.json``, so self-tuning, its
signal and threshold, and lambda are switched by writing a copy of the checkpoint whose stored
config has them changed (the weights are the same files; the manifest is rewritten so the copy
verifies). Only the evaluation-time fields may change; the copy is written atomically. The copy
is not inside its run's folder, so give ``vlnkit eval`` the run's data flags (``--objects``).

    python -m vlnkit.agents.vimnet.retune RUN/checkpoint OUT --self-tuning --signal margin \\
        --threshold 0.4 --lam 0.6
    vlnkit eval OUT --episodes ... --objects REVERIE_BBOX --out sub.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

from vlnkit.agents import registry
from vlnkit.agents.vimnet.configuration_vimnet import VimNetConfig
from vlnkit.errors import ConfigError, DataFormatError
from vlnkit.io import write_json

EVAL_FIELDS = ("self_tuning", "backtrack_signal", "backtrack_threshold", "backtrack_patience",
               "max_backtracks", "backtrack_at_stop", "lam")


def retune_checkpoint(source: str | Path, out: str | Path, **changes: Any) -> Path:
    """Copy checkpoint ``source`` to ``out`` with the evaluation-time config ``changes``; ``out``."""
    source, out = Path(source).resolve(), Path(out)
    unknown = sorted(set(changes) - set(EVAL_FIELDS))
    if unknown:
        raise ConfigError(f"retune: {unknown} are not evaluation-time fields (allowed: {list(EVAL_FIELDS)})")
    meta_file = source / "model.json"
    if not meta_file.is_file():
        raise DataFormatError("not a checkpoint folder (no model.json)", path=source)
    meta = json.loads(meta_file.read_text())
    if meta.get("name") != VimNetConfig.name:
        raise DataFormatError(f"a checkpoint of {meta.get('name')!r}, not of vimnet", path=meta_file,
                              field="name")
    meta["config"] = {**meta["config"], **changes}
    registry.config_from_dict(meta["config"], expected=VimNetConfig.name)  # validates: a named ConfigError
    tmp = out.with_name(f".tmp-{out.name}-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(source, tmp)
    write_json(tmp / "model.json", meta)
    manifest = json.loads((tmp / "manifest.json").read_text())
    write_json(tmp / "manifest.json", {f: _sha256(tmp / f) for f in manifest})
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--self-tuning", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--signal", dest="backtrack_signal", default=None)
    p.add_argument("--threshold", dest="backtrack_threshold", type=float, default=None)
    p.add_argument("--patience", dest="backtrack_patience", type=int, default=None)
    p.add_argument("--max-backtracks", dest="max_backtracks", type=int, default=None)
    p.add_argument("--lam", type=float, default=None)
    args = vars(p.parse_args(argv))
    source, out = args.pop("checkpoint"), args.pop("out")
    print(retune_checkpoint(source, out, **{k: v for k, v in args.items() if v is not None}))


if __name__ == "__main__":
    main()
