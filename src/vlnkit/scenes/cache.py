"""On-disk cache of compiled nav-graphs, keyed by the bytes of the source file."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from vlnkit.io import atomic_open
from vlnkit.scenes.graph import NavGraph

CACHE_VERSION = 1
_ARRAYS = ("positions", "heights", "included", "unobstructed", "distances", "next_hop",
           "indptr", "indices", "weights")


def default_cache_dir() -> Path:
    """``$VLNKIT_CACHE``, else ``$XDG_CACHE_HOME/vlnkit``, else ``~/.cache/vlnkit``."""
    if os.environ.get("VLNKIT_CACHE"):
        return Path(os.environ["VLNKIT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "vlnkit"


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cache_file(cache_dir: Path, scan: str, digest: str) -> Path:
    return cache_dir / "navgraphs" / f"{scan}-{digest[:16]}-v{CACHE_VERSION}.npz"


def load_cached(cache_dir: Path, scan: str, digest: str) -> NavGraph | None:
    """The cached graph for this exact source digest, or None (a stale or broken cache is ignored)."""
    path = _cache_file(cache_dir, scan, digest)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["digest"]) != digest or int(z["version"]) != CACHE_VERSION:
                return None
            arrays = {name: z[name] for name in _ARRAYS}
            viewpoints = tuple(str(v) for v in z["viewpoints"])
    except (OSError, KeyError, ValueError):
        return None
    return NavGraph(scan=scan, viewpoints=viewpoints, **arrays)


def store_cached(cache_dir: Path, graph: NavGraph, digest: str) -> None:
    """Write a compiled graph atomically; failures to write (read-only disk) are not fatal."""
    path = _cache_file(cache_dir, graph.scan, digest)
    arrays = {name: getattr(graph, name) for name in _ARRAYS}
    try:
        with atomic_open(path, "wb") as handle:
            np.savez(handle, digest=np.array(digest), version=np.array(CACHE_VERSION),
                     viewpoints=np.array(graph.viewpoints), **arrays)
    except OSError:
        pass
