"""Fine-Grained R2R (``FGR2R_{split}.json``): reader and writer.

Records are R2R records plus ``new_instructions``, a *stringified* Python list (one entry per
instruction, each a list of sub-instructions, each a list of words), and ``chunk_view`` (one
entry per instruction, a list of 1-based inclusive ``[start, end]`` viewpoint spans, one per
sub-instruction).

The published files may hold fewer sub-instruction entries than instructions: in
``FGR2R_val_seen.json`` path 757 has 4 instructions but 3 entries. Entries then belong to the
first instructions in order, and the rest get no sub-instructions.
"""

from __future__ import annotations

import ast
import dataclasses
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from vlnkit.datasets.episode import Episode
from vlnkit.datasets.r2r import parse_records, r2r_episodes, r2r_groups, r2r_record
from vlnkit.errors import DataFormatError
from vlnkit.io import read_json, require, require_list_of, write_json

Words = list[list[str]]  # one instruction's sub-instructions, each a list of words


def _is_words(entry: Any) -> bool:
    return isinstance(entry, list) and all(
        isinstance(sub, list) and all(isinstance(w, str) for w in sub) for sub in entry
    )


def parse_new_instructions(record: Any, path: str | Path, index: int) -> list[Words]:
    """The ``new_instructions`` field, parsed safely with ``ast.literal_eval`` and checked."""
    text = require(record, "new_instructions", str, path, index)
    try:
        value = ast.literal_eval(text)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as err:
        raise DataFormatError(
            f"not a Python list literal: {err}", path=path, record=index, field="new_instructions"
        ) from None
    if not isinstance(value, list) or not all(_is_words(entry) for entry in value):
        raise DataFormatError(
            "expected a list (per instruction) of lists (sub-instructions) of word strings",
            path=path, record=index, field="new_instructions",
        )
    for entry in value:
        if any(not w or " " in w for sub in entry for w in sub):
            raise DataFormatError(
                "a word is empty or contains a space", path=path, record=index, field="new_instructions"
            )
    return value


def _is_span(span: Any) -> bool:
    return (isinstance(span, list) and len(span) == 2
            and all(isinstance(x, int) and not isinstance(x, bool) for x in span))


def parse_chunk_view(record: Any, path: str | Path, index: int, n_views: int) -> list[list[list[int]]]:
    """The ``chunk_view`` field: per instruction, ``[start, end]`` spans within 1..``n_views``."""
    value = require_list_of(record, "chunk_view", list, path, index, nonempty=False)
    for k, spans in enumerate(value):
        if not all(_is_span(span) for span in spans):
            raise DataFormatError(
                f"item {k}: expected a list of [start, end] integer pairs",
                path=path, record=index, field="chunk_view",
            )
        for start, end in spans:
            if not 1 <= start <= end <= n_views:
                raise DataFormatError(
                    f"item {k}: span [{start}, {end}] not within 1..{n_views} (the path's viewpoints)",
                    path=path, record=index, field="chunk_view",
                )
    return value


def fgr2r_episodes(record: Any, path: str | Path, index: int) -> list[Episode]:
    """The episodes of one FGR2R record, with sub-instructions and their viewpoint spans."""
    episodes = r2r_episodes(record, path, index)
    words = parse_new_instructions(record, path, index)
    spans = parse_chunk_view(record, path, index, len(episodes[0].path))
    if len(words) != len(spans) or len(words) > len(episodes):
        raise DataFormatError(
            f"{len(words)} sub-instruction entries, {len(spans)} chunk_view entries, "
            f"{len(episodes)} instructions", path=path, record=index, field="chunk_view",
        )
    for k, (subs, views) in enumerate(zip(words, spans, strict=False)):
        if len(subs) != len(views):
            raise DataFormatError(
                f"instruction {k}: {len(subs)} sub-instructions but {len(views)} spans",
                path=path, record=index, field="chunk_view",
            )
        episodes[k] = dataclasses.replace(
            episodes[k],
            sub_instructions=tuple(" ".join(sub) for sub in subs),
            chunk_view=tuple((start, end) for start, end in views),
        )
    return episodes


def parse_fgr2r(data: Any, path: str | Path) -> list[Episode]:
    """Episodes from the parsed content of a Fine-Grained R2R file."""
    return parse_records(data, path, fgr2r_episodes, "path_id")


def read_fgr2r(path: str | Path) -> list[Episode]:
    """Read a Fine-Grained R2R file (``FGR2R_{split}.json``) into one episode per instruction."""
    return parse_fgr2r(read_json(path), path)


def fgr2r_record(group: list[Episode], path: str | Path) -> dict[str, Any]:
    """The FGR2R record of one group of episodes; entries run to the last with sub-instructions."""
    record = r2r_record(group, path)
    n = max((k + 1 for k, e in enumerate(group) if e.sub_instructions), default=0)
    for episode in group[:n]:
        if len(episode.sub_instructions) != len(episode.chunk_view):
            raise DataFormatError(
                f"{len(episode.sub_instructions)} sub-instructions but {len(episode.chunk_view)} spans",
                path=path, record=episode.instr_id, field="chunk_view",
            )
    words = [[sub.split(" ") if sub else [] for sub in e.sub_instructions] for e in group[:n]]
    record["new_instructions"] = str(words)  # the Python repr the published files use
    record["chunk_view"] = [[list(span) for span in e.chunk_view] for e in group[:n]]
    return record


def write_fgr2r(path: str | Path, episodes: Iterable[Episode]) -> None:
    """Write episodes as a Fine-Grained R2R file, one record per ``path_id`` (atomic)."""
    write_json(path, [fgr2r_record(group, path) for group in r2r_groups(episodes, path)])
