"""The one base of every component's config: typed checks, range checks, help text, JSON round trip.

A config is a frozen dataclass deriving :class:`ConfigBase`. Its ``__post_init__`` checks each
field's value against the field's annotation (int, float, bool, str, Path, tuples, ``X | None``,
nested dataclasses), then calls ``validate`` for ranges and cross-field rules; a bad value
raises :class:`~vlnkit.errors.ConfigError` naming the class, the field, what was expected and
what arrived. Each field carries its help text in its metadata, declared with :func:`option`::

    @dataclass(frozen=True)
    class WalkConfig(ConfigBase):
        name: ClassVar[str] = "walk"
        steps: int = option(30, help="Actions per episode before truncation.")

The CLI reads that text (:func:`field_docs`) for ``--help``. ``to_dict`` records the
component's registry ``name`` beside the fields (so a checkpoint's ``config.json`` says which
model it belongs to); ``from_dict`` refuses unknown keys and a config of another component.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, ClassVar, TypeVar, Union

from vlnkit.errors import ConfigError

C = TypeVar("C", bound="ConfigBase")
HELP_KEY = "help"  # the dataclass field metadata key that holds a field's help text
_KINDS = {int: "an integer", float: "a number", bool: "true/false", str: "a string",
          Path: "a path"}


def option(default: Any = dataclasses.MISSING, *, help: str, factory: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with a default (or a default ``factory``) and its help text in its metadata."""
    return dataclasses.field(default=default, default_factory=factory, metadata={HELP_KEY: help})


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> help text of a dataclass config ("" for a field declared without any)."""
    return {f.name: str(f.metadata.get(HELP_KEY, "")) for f in dataclasses.fields(cls)}


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """The resolved field annotations of a dataclass (cached per class)."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _fits(value: Any, kind: Any) -> bool:
    """Whether ``value`` is of the annotated ``kind`` (scalars, Path, tuples, X | None, dataclasses)."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (Union, types.UnionType):
        return any(_fits(value, k) for k in args)
    if kind is type(None):
        return value is None
    if origin is tuple:
        if not isinstance(value, tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_fits(v, args[0]) for v in value)
        return len(value) == len(args) and all(_fits(v, k) for v, k in zip(value, args, strict=True))
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, (int, float))
    return isinstance(value, kind)


def _describe(kind: Any) -> str:
    """Words for an annotated kind, for error messages."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(k) for k in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0]).removeprefix('a ').removeprefix('an ')}s"
        return f"a list of {len(args)}: ({', '.join(_describe(k) for k in args)})"
    if kind is type(None):
        return "null"
    if dataclasses.is_dataclass(kind):
        return f"a {getattr(kind, '__name__', kind)}"
    return _KINDS.get(kind, getattr(kind, "__name__", str(kind)))


def _non_finite(value: Any) -> bool:
    """Whether ``value`` (or an item of a tuple value) is a float NaN or infinity."""
    if isinstance(value, tuple):
        return any(_non_finite(v) for v in value)
    return isinstance(value, float) and not math.isfinite(value)


def _to_json(value: Any) -> Any:
    """A field value as JSON-ready data (configs as dicts, tuples as lists, paths as strings)."""
    if isinstance(value, ConfigBase):
        return value.to_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, tuple):
        return [_to_json(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _from_json(kind: Any, value: Any) -> Any:
    """A JSON value turned back into the annotated ``kind`` where JSON lost it (tuples, paths, configs)."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        return _from_json(next((k for k in args if k is not type(None)), kind), value)
    if isinstance(kind, type) and issubclass(kind, ConfigBase):
        return kind.from_dict(value)
    if dataclasses.is_dataclass(kind) and isinstance(value, dict):
        cls = typing.cast(type, kind)
        hints = _hints(cls)
        return cls(**{k: _from_json(hints[k], v) if k in hints else v for k, v in value.items()})
    if origin is tuple and isinstance(value, list):
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_json(args[0], v) for v in value)
        if len(args) == len(value):
            return tuple(_from_json(k, v) for k, v in zip(args, value, strict=True))
        return tuple(value)  # the wrong length: the type check names the field
    if kind is Path and isinstance(value, str):
        return Path(value)
    return value


@dataclasses.dataclass(frozen=True)
class ConfigBase:
    """Typed, validated, documented, JSON-round-tripping dataclass config."""

    name: ClassVar[str] = ""  # registry name of the component (empty for parts of a config)

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in dataclasses.fields(self):
            value, kind = getattr(self, f.name), hints[f.name]
            if not _fits(value, kind):
                self.fail(f.name, _describe(kind), value)
            if _non_finite(value):
                self.fail(f.name, f"a finite {_describe(kind).removeprefix('a ')}", value)
        self.validate()

    def validate(self) -> None:
        """Range checks and cross-field rules beyond the types (subclasses extend)."""

    def fail(self, field: str, expected: str, got: Any) -> typing.NoReturn:
        """Raise the ConfigError naming this config's field, what was expected and what arrived."""
        raise ConfigError(f"{type(self).__name__}.{field}: expected {expected}, got {got!r:.200}")

    def check_positive(self, *fields: str) -> None:
        """Each field must be an integer >= 1."""
        for f in fields:
            if getattr(self, f) < 1:
                self.fail(f, "an integer >= 1", getattr(self, f))

    def check_above_zero(self, *fields: str) -> None:
        """Each field must be a number > 0."""
        for f in fields:
            if not getattr(self, f) > 0:
                self.fail(f, "a number > 0", getattr(self, f))

    def check_fraction(self, *fields: str) -> None:
        """Each field must be a probability in [0, 1)."""
        for f in fields:
            if not 0.0 <= getattr(self, f) < 1.0:
                self.fail(f, "a number in [0, 1)", getattr(self, f))

    def check_choice(self, field: str, known: typing.Sequence[str]) -> None:
        """The field must be one of ``known``."""
        if getattr(self, field) not in known:
            self.fail(field, f"one of {', '.join(known)}", getattr(self, field))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (nested configs as dicts, tuples as lists, paths as strings), ``name`` first."""
        out: dict[str, Any] = {"name": self.name} if self.name else {}
        for f in dataclasses.fields(self):
            out[f.name] = _to_json(getattr(self, f.name))
        return out

    @classmethod
    def from_dict(cls: type[C], data: Any) -> C:
        """The config of :meth:`to_dict`'s output; unknown keys or another component's name are refused."""
        if not isinstance(data, dict):
            raise ConfigError(f"{cls.__name__}: expected an object, got {type(data).__name__}")
        data = dict(data)
        given = data.pop("name", cls.name)
        if given != cls.name:
            raise ConfigError(f"{cls.__name__}: this config is for model {given!r}, not {cls.name!r}")
        hints = _hints(cls)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown field(s) {unknown}; known: {sorted(known)}")
        return cls(**{key: _from_json(hints[key], value) for key, value in data.items()})
