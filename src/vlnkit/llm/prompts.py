"""Versioned prompt templates shipped as package data: ``{package}/prompts/{version}/{name}.txt``.

A template is plain text with ``$name`` placeholders (:class:`string.Template`); a missing
placeholder value is an error naming the template, never a silently empty prompt.
"""

from __future__ import annotations

import string
from collections.abc import Mapping
from functools import lru_cache
from importlib import resources

from vlnkit.errors import ConfigError, DataFormatError


@lru_cache(maxsize=64)
def load_template(package: str, version: str, name: str) -> string.Template:
    """The template ``prompts/{version}/{name}.txt`` inside ``package``."""
    folder = resources.files(package).joinpath("prompts", version)
    if not folder.is_dir():
        raise ConfigError(f"prompt version {version!r}: no folder {package}/prompts/{version}")
    path = folder.joinpath(f"{name}.txt")
    if not path.is_file():
        raise ConfigError(
            f"prompt {name!r} of version {version!r}: no file {package}/prompts/{version}/{name}.txt"
        )
    return string.Template(path.read_text(encoding="utf-8"))


def fill(template: string.Template, values: Mapping[str, object], *, name: str = "prompt") -> str:
    """The template with every placeholder replaced; a missing value names the template and field."""
    try:
        return template.substitute({k: str(v) for k, v in values.items()})
    except KeyError as exc:
        raise DataFormatError("no value for a placeholder", record=name, field=str(exc.args[0])) from None
