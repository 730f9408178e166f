"""The exceptions vlnkit raises for bad input, each naming where the problem is."""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path


class VlnkitError(Exception):
    """Base class of every error vlnkit raises on purpose."""


class DataFormatError(VlnkitError, ValueError):
    """A data file is unreadable, malformed, or a record misses or mistypes a field."""

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        record: int | str | None = None,
        field: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.record = record
        self.field = field
        where = []
        if self.path is not None:
            where.append(self.path)
        if record is not None:
            where.append(f"record {record}")
        if field is not None:
            where.append(f"field {field!r}")
        prefix = ": ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class UnknownScanError(DataFormatError, KeyError):
    """A scan id that no loaded connectivity file defines."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class UnknownViewpointError(DataFormatError, KeyError):
    """A viewpoint id that is not in its scan (or not an included viewpoint)."""

    def __str__(self) -> str:
        return str(self.args[0])


class TrajectoryError(DataFormatError):
    """A predicted trajectory that breaks the rules of the graph (e.g. jumps between viewpoints)."""


class SubmissionError(DataFormatError):
    """A submission whose set of instruction ids does not match the episodes."""


class ConfigError(VlnkitError, ValueError):
    """A configuration value that is out of range or of the wrong kind."""


class UnknownNameError(VlnkitError, KeyError):
    """A name looked up in a registry that does not hold it."""

    def __init__(self, kind: str, name: str, known: Iterable[str]) -> None:
        known = sorted(known)
        hint = difflib.get_close_matches(name, known, n=1)
        msg = f"unknown {kind} {name!r}; known: {', '.join(known)}"
        if hint:
            msg += f" (did you mean {hint[0]!r}?)"
        super().__init__(msg)

    def __str__(self) -> str:
        return str(self.args[0])


class NonFiniteLossError(VlnkitError, ArithmeticError):
    """Training produced a NaN or infinite loss (or gradient norm); the run stops before saving."""


class LLMCallError(VlnkitError):
    """The ``llm`` extra or a local model is missing, or an LLM client was misused.

    Not raised for a failed request: :class:`vlnkit.llm.client.ChatClient` records those.
    """
