"""File helpers shared by every layer: JSON reading with named errors, atomic writes."""

from __future__ import annotations

import gzip
import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from vlnkit.errors import DataFormatError
from vlnkit.validation import describe, finite_float, fitting_int, identifier


def read_json(path: str | Path) -> Any:
    """Load a JSON (or ``.json.gz``) file; unreadable or malformed content is a named error."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DataFormatError("file not found", path=path) from None
    except OSError as err:
        raise DataFormatError(f"cannot read file: {err}", path=path) from None
    if path.suffix == ".gz":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as err:
            raise DataFormatError(f"not a valid gzip file: {err}", path=path) from None
    return parse_json(raw, path)


def parse_json(raw: bytes | str, path: str | Path) -> Any:
    """Parse JSON text read from ``path``; too deep, malformed or non-UTF-8 text is a named error.

    Depth is bounded by the parser itself: past about 1,000 levels it raises RecursionError (a
    clean C-level check), reported here by name. A pre-scan of the text would cost more than
    parsing it (1 s for VLN-CE's 18 MB train split), and shallower nesting where a number
    belongs is refused by the readers' field checks.
    """
    try:
        return json.loads(raw)
    except json.JSONDecodeError as err:
        raise DataFormatError(
            f"malformed JSON at line {err.lineno} column {err.colno}: {err.msg}", path=path
        ) from None
    except UnicodeDecodeError as err:
        raise DataFormatError(f"not UTF-8 text: {err}", path=path) from None
    except RecursionError:
        raise DataFormatError("JSON nests too deeply to parse (over ~1,000 levels)", path=path) from None
    except ValueError as err:  # e.g. an integer literal of more than 4,300 digits
        raise DataFormatError(f"unreadable JSON value: {err}", path=path) from None


_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true/false",
          list: "a list", dict: "an object"}


def _matches(value: Any, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):  # JSON true is not a number here
        return False
    if kind is float:
        return isinstance(value, (int, float))
    return isinstance(value, kind)


def require(record: Any, name: str, kind: type, path: str | Path, index: int | str) -> Any:
    """Return ``record[name]``, raising a named error when it is missing or not of ``kind``."""
    if not isinstance(record, dict):
        raise DataFormatError(
            f"expected an object, got {type(record).__name__}", path=path, record=index
        )
    if name not in record:
        raise DataFormatError("missing field", path=path, record=index, field=name)
    value = record[name]
    if not _matches(value, kind):
        raise DataFormatError(
            f"expected {_NAMES.get(kind, kind.__name__)}, got {describe(value)}",
            path=path, record=index, field=name,
        )
    return value


def require_list_of(
    record: Any, name: str, kind: type, path: str | Path, index: int | str, *, nonempty: bool = True
) -> list[Any]:
    """Return ``record[name]`` checked to be a list whose items are all of ``kind``."""
    value = require(record, name, list, path, index)
    if nonempty and not value:
        raise DataFormatError("expected a non-empty list", path=path, record=index, field=name)
    for k, item in enumerate(value):
        if not _matches(item, kind):
            raise DataFormatError(
                f"item {k}: expected {_NAMES.get(kind, kind.__name__)}, got {describe(item)}",
                path=path, record=index, field=name,
            )
    return value


def require_float(
    record: Any, name: str, path: str | Path, index: int | str, *, lo: float = -math.inf,
    hi: float = math.inf,
) -> float:
    """``record[name]`` as a finite float within ``[lo, hi]`` (NaN, Infinity and huge ints refused)."""
    return finite_float(require(record, name, float, path, index), path=path, record=index, field=name,
                        lo=lo, hi=hi)


def require_int(record: Any, name: str, path: str | Path, index: int | str, *, lo: int = -(2**63),
                hi: int = 2**63 - 1) -> int:
    """``record[name]`` as an int within ``[lo, hi]`` (by default one that fits int64)."""
    return fitting_int(require(record, name, int, path, index), path=path, record=index, field=name,
                       lo=lo, hi=hi)


def require_id(record: Any, name: str, path: str | Path, index: int | str) -> str:
    """``record[name]`` as a non-empty id string (a scan, viewpoint or instruction id)."""
    return identifier(require(record, name, str, path, index), path=path, record=index, field=name)


def require_ids(record: Any, name: str, path: str | Path, index: int | str, *,
                nonempty: bool = True) -> list[str]:
    """``record[name]`` as a list of non-empty id strings."""
    values = require_list_of(record, name, str, path, index, nonempty=nonempty)
    for k, value in enumerate(values):
        identifier(value, path=path, record=index, field=f"{name}[{k}]")
    return values


@contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; rename it over ``path`` only when the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextmanager
def exclusive_lock(path: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on ``<path>.lock`` for the block, so that processes which read,
    change and rewrite ``path`` take turns (POSIX ``flock``; without ``fcntl``, no lock)."""
    lock = Path(f"{path}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # not POSIX: the caller's read-modify-write is unguarded
        yield
        return
    with open(lock, "a") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def write_json(path: str | Path, data: Any, *, indent: int | None = None) -> None:
    """Write JSON atomically; ``.json.gz`` paths are gzip-compressed (deterministic bytes)."""
    text = json.dumps(data, indent=indent)
    if str(path).endswith(".gz"):
        with atomic_open(path, "wb") as handle:
            handle.write(gzip.compress(text.encode(), mtime=0))
    else:
        with atomic_open(path, "w") as handle:
            handle.write(text)
