"""``vlnkit view``: browse episodes, trajectories and per-episode scores in a web page.

The viewer is a static site: ``index.html``, ``app.js`` and ``style.css`` (package data) read
their data from JavaScript files (``data/index.js``, ``data/scans/{scan}.js``) and pictures
(``img/plan/...``, ``img/pano/...``). :class:`vlnkit.viewer.site.Site` makes every file on
request; :mod:`vlnkit.viewer.server` serves them on 127.0.0.1 and
:func:`vlnkit.viewer.site.export_site` writes the same files to a folder that opens without a
server (data in ``<script>`` files, not fetched JSON, because browsers refuse ``fetch`` from
``file://``).

Layers: it reads datasets, scenes, evaluation and worlds (layer 9, beside ``worlds``).
"""

from vlnkit.viewer.config import ViewConfig
from vlnkit.viewer.runs import Run, ViewData, load_view_data

__all__ = ["Run", "ViewConfig", "ViewData", "load_view_data"]
