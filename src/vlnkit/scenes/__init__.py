"""Scenes: viewpoints, positions, edges and shortest paths, loaded from files."""

from vlnkit.scenes.connectivity import (
    connectivity_records,
    list_scans,
    load_connectivity_file,
    parse_connectivity,
    write_connectivity,
)
from vlnkit.scenes.graph import NO_HOP, NavGraph, compile_graph
from vlnkit.scenes.scenes import Scenes

__all__ = [
    "NO_HOP",
    "NavGraph",
    "Scenes",
    "compile_graph",
    "connectivity_records",
    "list_scans",
    "load_connectivity_file",
    "parse_connectivity",
    "write_connectivity",
]
