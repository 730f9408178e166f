"""Houses to and from JSON (``houses/{scan}.json`` in a built world), with a content hash."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, write_json
from vlnkit.scenes.procedural.house import Door, House, HouseObject, Room, Solid, Viewpoint

HOUSE_FORMAT = 1
_PARTS: dict[str, type] = {
    "rooms": Room, "solids": Solid, "doors": Door, "objects": HouseObject, "viewpoints": Viewpoint,
}


def house_to_dict(house: House) -> dict[str, Any]:
    """A JSON-ready dict of a house (tuples become lists)."""
    data = asdict(house)
    data["format"] = HOUSE_FORMAT
    return data


def _tuplify(value: Any) -> Any:
    return tuple(_tuplify(v) for v in value) if isinstance(value, list) else value


def _part(cls: type, record: Any, path: Path, where: str) -> Any:
    names = {f.name for f in fields(cls)}
    if not isinstance(record, dict) or not names >= set(record):
        raise DataFormatError(f"expected an object with fields {sorted(names)}", path=path, record=where)
    try:
        return cls(**{k: _tuplify(v) for k, v in record.items()})
    except TypeError as err:
        raise DataFormatError(str(err), path=path, record=where) from None


def house_from_dict(data: Any, path: str | Path = "<house>") -> House:
    """Rebuild a House from :func:`house_to_dict`'s output, validating its parts."""
    path = Path(path)
    if not isinstance(data, dict) or data.get("format") != HOUSE_FORMAT:
        raise DataFormatError(f"not a vlnkit house file (format {HOUSE_FORMAT})", path=path)
    parts = {
        key: tuple(_part(cls, r, path, f"{key}[{i}]") for i, r in enumerate(data.get(key, [])))
        for key, cls in _PARTS.items()
    }
    try:
        return House(
            scan=data["scan"], seed=data["seed"], storeys=data["storeys"], **parts,
            edges=tuple(tuple(e) for e in data.get("edges", [])),
            extent=tuple(data["extent"]), meta=dict(data.get("meta", {})),
        )
    except KeyError as err:
        raise DataFormatError("missing field", path=path, field=str(err.args[0])) from None


def write_house(path: str | Path, house: House) -> None:
    """Write a house file atomically."""
    write_json(path, house_to_dict(house))


def read_house(path: str | Path) -> House:
    """Read a house file."""
    return house_from_dict(read_json(path), path)


def house_digest(house: House) -> str:
    """SHA-256 of the house's canonical JSON: equal for equal houses."""
    text = json.dumps(house_to_dict(house), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
