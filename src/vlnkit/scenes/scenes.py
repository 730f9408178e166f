"""A lazily loaded collection of nav-graphs read from a connectivity folder."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

from vlnkit.errors import UnknownScanError
from vlnkit.scenes.cache import default_cache_dir, file_digest, load_cached, store_cached
from vlnkit.scenes.connectivity import connectivity_path, list_scans, load_connectivity_file
from vlnkit.scenes.graph import NavGraph


class Scenes:
    """Scan id -> compiled :class:`NavGraph`, loaded on first use and cached on disk.

    ``cache_dir=None`` uses :func:`default_cache_dir`; ``cache=False`` never touches the disk
    cache. A cache entry is trusted only when it was built from a file with the same bytes.
    """

    def __init__(
        self, directory: str | Path, *, cache_dir: str | Path | None = None, cache: bool = True
    ) -> None:
        self.directory = Path(directory)
        self.available = list_scans(self.directory)
        self._cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self._use_cache = cache
        self._graphs: dict[str, NavGraph] = {}

    def __contains__(self, scan: object) -> bool:
        return isinstance(scan, str) and (
            scan in self._graphs or connectivity_path(self.directory, scan).exists()
        )

    def __getitem__(self, scan: str) -> NavGraph:
        graph = self._graphs.get(scan)
        if graph is None:
            graph = self._load(scan)
            self._graphs[scan] = graph
        return graph

    def __iter__(self) -> Iterator[str]:
        return iter(self.available)

    def __len__(self) -> int:
        return len(self.available)

    def load(self, scans: Iterable[str]) -> dict[str, NavGraph]:
        """Load several scans at once and return them by id."""
        return {scan: self[scan] for scan in scans}

    def _load(self, scan: str) -> NavGraph:
        path = connectivity_path(self.directory, scan)
        if not path.exists():
            raise UnknownScanError(
                f"scan {scan!r} has no connectivity file {path.name} in {self.directory}"
            )
        if not self._use_cache:
            return load_connectivity_file(self.directory, scan)
        digest = file_digest(path)
        graph = load_cached(self._cache_dir, scan, digest)
        if graph is None:
            graph = load_connectivity_file(self.directory, scan)
            store_cached(self._cache_dir, graph, digest)
        return graph
