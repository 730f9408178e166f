"""Datasets: one typed :class:`Episode` for every format, with a reader and writer per format."""

from vlnkit.datasets.episode import ContinuousInfo, Episode
from vlnkit.datasets.fgr2r import parse_fgr2r, read_fgr2r, write_fgr2r
from vlnkit.datasets.r2r import parse_r2r, read_r2r, write_r2r
from vlnkit.datasets.r2r_ce import (
    GroundTruth,
    Vocabulary,
    heading_from_rotation,
    parse_r2r_ce,
    read_embeddings,
    read_r2r_ce,
    read_r2r_ce_gt,
    read_vocab,
    write_embeddings,
    write_r2r_ce,
    write_r2r_ce_gt,
)
from vlnkit.datasets.registry import FORMATS, get_reader, index_episodes, load_episodes
from vlnkit.datasets.reverie import parse_reverie, read_reverie, write_reverie

__all__ = [
    "FORMATS",
    "ContinuousInfo",
    "Episode",
    "GroundTruth",
    "Vocabulary",
    "get_reader",
    "heading_from_rotation",
    "index_episodes",
    "load_episodes",
    "parse_fgr2r",
    "parse_r2r",
    "parse_r2r_ce",
    "parse_reverie",
    "read_embeddings",
    "read_fgr2r",
    "read_r2r",
    "read_r2r_ce",
    "read_r2r_ce_gt",
    "read_reverie",
    "read_vocab",
    "write_embeddings",
    "write_fgr2r",
    "write_r2r",
    "write_r2r_ce",
    "write_r2r_ce_gt",
    "write_reverie",
]
