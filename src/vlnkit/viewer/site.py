"""The viewer's files, made on request (the server) or all at once (``--export DIR``).

``index.html``, ``app.js`` and ``style.css`` are package data. Data files are JavaScript that
hands one JSON value to the page: ``vlnkit.receive(key, value)``; when making one fails, the
file reports the error instead (``vlnkit.fail(key, message)``), so the page says what went wrong
instead of staying blank.
"""

from __future__ import annotations

import json
import re
import sys
import threading
from collections.abc import Callable, Iterator
from importlib import resources
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vlnkit.errors import VlnkitError
from vlnkit.io import atomic_open
from vlnkit.paths import check_output_dir
from vlnkit.scenes.procedural.house import House
from vlnkit.viewer.payload import index_payload, scan_payload, visited_viewpoints
from vlnkit.viewer.runs import ViewData

STATIC = ("index.html", "app.js", "style.css")
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".css": "text/css; charset=utf-8", ".png": "image/png"}
_SCAN_JS = re.compile(r"data/scans/([^/]+)\.js")
_PLAN = re.compile(r"img/plan/([^/]+)_(\d+)\.png")
_PANO = re.compile(r"img/pano/([^/]+)/([^/]+)\.png")


def data_script(key: str, value: Any) -> bytes:
    """A data file: the page's ``vlnkit.receive(key, value)`` call."""
    return f"vlnkit.receive({json.dumps(key)}, {json.dumps(value, separators=(',', ':'))});\n".encode()


def failure_script(key: str, message: str) -> bytes:
    """A data file that makes the page show ``message`` where the data would have gone."""
    return f"vlnkit.fail({json.dumps(key)}, {json.dumps(message)});\n".encode()


class Site:
    """Path -> file content for one view, each made once and kept (safe across server threads)."""

    def __init__(self, data: ViewData) -> None:
        self.data = data
        self.scans = sorted({e.scan for e in data.episodes})
        self._houses: dict[str, House] = {}
        self._made: dict[str, bytes] = {}
        self._lock = threading.Lock()

    def house(self, scan: str) -> House | None:
        """The procedural house of a scan (None on a real nav-graph)."""
        if self.data.world is None:
            return None
        if scan not in self._houses:
            from vlnkit.scenes.procedural.serialize import read_house

            self._houses[scan] = read_house(self.data.world / "houses" / f"{scan}.json")
        return self._houses[scan]

    def get(self, path: str) -> bytes | None:
        """The content of ``path`` (relative, '/'-separated), or None when the site has no such file."""
        with self._lock:
            if path not in self._made:
                maker = self._maker(path)
                if maker is None:
                    return None
                self._made[path] = maker()
            return self._made[path]

    def _maker(self, path: str) -> Callable[[], bytes] | None:
        if path in STATIC:
            return lambda: resources.files("vlnkit.viewer").joinpath("static", path).read_bytes()
        if path == "data/index.js":
            return lambda: data_script("index", index_payload(self.data))
        found = _SCAN_JS.fullmatch(path)
        if found and found[1] in self.scans:
            return lambda: self._scan_script(found[1])
        return self._picture_maker(path)

    def _scan_script(self, scan: str) -> bytes:
        key = f"scan:{scan}"
        try:
            return data_script(key, scan_payload(self.data, scan, self.house(scan)))
        except VlnkitError as err:  # a bad annotation file, say: the page shows it, the terminal too
            print(f"vlnkit view: error: {err}", file=sys.stderr)
            return failure_script(key, str(err))

    def _picture_maker(self, path: str) -> Callable[[], bytes] | None:
        from vlnkit.viewer.pictures import panorama_png, plan_png

        plan, pano = _PLAN.fullmatch(path), _PANO.fullmatch(path)
        config = self.data.config
        found = plan or pano
        house = self.house(found[1]) if found and found[1] in self.scans else None
        if house is None:
            return None
        if plan and int(plan[2]) < house.storeys:
            return lambda: plan_png(house, int(plan[2]))
        if pano and config.panoramas and any(v.viewpoint_id == pano[2] for v in house.viewpoints):
            return lambda: panorama_png(house, pano[2], config.panorama_width, config.panorama_height)
        return None

    def paths(self) -> Iterator[str]:
        """Every file an export writes: the page, the table, each scan's data, plans and panoramas."""
        yield from STATIC
        yield "data/index.js"
        for scan in self.scans:
            yield f"data/scans/{scan}.js"
            house = self.house(scan)
            if house is None:
                continue
            yield from (f"img/plan/{scan}_{s}.png" for s in range(house.storeys))
            if self.data.config.panoramas:
                payload = scan_payload(self.data, scan, house)
                yield from (f"img/pano/{scan}/{vp}.png" for vp in visited_viewpoints(payload))


def export_site(site: Site, out: Path, *, progress: bool = True) -> int:
    """Write every file of the site under ``out`` (each atomically); the number of files written."""
    check_output_dir(out, "--export")
    paths = list(site.paths())
    for path in tqdm(paths, desc="vlnkit view: export", unit="file", disable=not progress, file=sys.stderr):
        content = site.get(path)
        if content is None:  # paths() lists only what get() makes
            raise VlnkitError(f"internal: the site lists {path} but cannot make it")
        with atomic_open(out / path, "wb") as handle:
            handle.write(content)
        (out / path).chmod(0o644)  # readable by a web server of another user (mkstemp made it 0600)
    return len(paths)
