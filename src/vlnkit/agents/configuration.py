"""The base of every learned model's config: typed checks, range checks, JSON round trip.

A config is a frozen dataclass whose ``__post_init__`` checks each field's type (from its
annotation) and then its range (``validate``), raising :class:`~vlnkit.errors.ConfigError` that
names the class, the field, what was expected and what arrived. ``to_dict`` records the
model's registry ``name`` beside the fields, so a checkpoint's ``config.json`` says which model
it belongs to; ``from_dict`` refuses unknown keys and a config of another model.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, ClassVar, TypeVar, Union

from vlnkit.errors import ConfigError

C = TypeVar("C", bound="ConfigBase")
_KINDS = {int: "an integer", float: "a number", bool: "true/false", str: "a string"}


def _fits(value: Any, kind: Any) -> bool:
    """Whether ``value`` is of the annotated ``kind`` (int, float, bool, str, tuple[str, ...], X | None)."""
    origin = typing.get_origin(kind)
    if origin in (Union, types.UnionType):
        return any(_fits(value, k) for k in typing.get_args(kind))
    if kind is type(None):
        return value is None
    if origin is tuple:
        item = typing.get_args(kind)[0]
        return isinstance(value, tuple) and all(_fits(v, item) for v in value)
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, (int, float))
    return isinstance(value, kind)


def _describe(kind: Any) -> str:
    """Words for an annotated kind, for error messages."""
    origin = typing.get_origin(kind)
    if origin in (Union, types.UnionType):
        return " or ".join(_describe(k) for k in typing.get_args(kind))
    if origin is tuple:
        return f"a list of {_describe(typing.get_args(kind)[0])}s"
    if kind is type(None):
        return "null"
    return _KINDS.get(kind, getattr(kind, "__name__", str(kind)))


@dataclasses.dataclass(frozen=True)
class ConfigBase:
    """Typed, validated, JSON-round-tripping dataclass config."""

    name: ClassVar[str] = ""  # registry name of the model (empty for parts of a config)

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if dataclasses.is_dataclass(hints[f.name]):
                if not isinstance(value, hints[f.name]):
                    self.fail(f.name, f"a {hints[f.name].__name__}", value)
            elif not _fits(value, hints[f.name]):
                self.fail(f.name, _describe(hints[f.name]), value)
        self.validate()

    def validate(self) -> None:
        """Range checks beyond the types (subclasses extend)."""

    def fail(self, field: str, expected: str, got: Any) -> typing.NoReturn:
        """Raise the ConfigError naming this config's field, what was expected and what arrived."""
        raise ConfigError(f"{type(self).__name__}.{field}: expected {expected}, got {got!r:.200}")

    def check_positive(self, *fields: str) -> None:
        """Each field must be an integer >= 1."""
        for f in fields:
            if getattr(self, f) < 1:
                self.fail(f, "an integer >= 1", getattr(self, f))

    def check_fraction(self, *fields: str) -> None:
        """Each field must be a probability in [0, 1)."""
        for f in fields:
            if not 0.0 <= getattr(self, f) < 1.0:
                self.fail(f, "a number in [0, 1)", getattr(self, f))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly fields (tuples as lists, nested configs as dicts), ``name`` first."""
        out: dict[str, Any] = {"name": self.name} if self.name else {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, ConfigBase):
                value = value.to_dict()
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls: type[C], data: Any) -> C:
        """The config of :meth:`to_dict`'s output; unknown keys or another model's name are refused."""
        if not isinstance(data, dict):
            raise ConfigError(f"{cls.__name__}: expected an object, got {type(data).__name__}")
        data = dict(data)
        given = data.pop("name", cls.name)
        if given != cls.name:
            raise ConfigError(f"{cls.__name__}: this config is for model {given!r}, not {cls.name!r}")
        hints = typing.get_type_hints(cls)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown field(s) {unknown}; known: {sorted(known)}")
        for key, value in data.items():
            kind = hints[key]
            if isinstance(kind, type) and issubclass(kind, ConfigBase):
                data[key] = kind.from_dict(value)
            elif typing.get_origin(kind) is tuple and isinstance(value, list):
                data[key] = tuple(value)
        return cls(**data)
