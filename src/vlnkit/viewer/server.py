"""Serve a :class:`~vlnkit.viewer.site.Site` on 127.0.0.1 with the standard library's HTTP server.

``http.server.ThreadingHTTPServer`` is enough here and adds no dependency: the viewer is a
read-only static site for one local user (its files are made once and kept), there is no
upload, session or websocket; and serving the very files ``--export`` writes keeps the two
from drifting apart.
"""

from __future__ import annotations

import errno
import posixpath
import sys
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import PurePosixPath
from typing import NoReturn
from urllib.parse import unquote, urlsplit

from vlnkit.errors import ConfigError
from vlnkit.viewer.site import TYPES, Site

HOST = "127.0.0.1"


def request_path(target: str) -> str | None:
    """The site path of a request target (``/`` is ``index.html``); None when it leaves the site."""
    path = unquote(urlsplit(target).path)
    clean = posixpath.normpath("/" + path.lstrip("/")).lstrip("/")
    if clean in ("", "."):
        return "index.html"
    if clean.startswith("..") or "\x00" in clean:
        return None
    return clean


def _handler(site: Site, quiet: bool) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            path = request_path(self.path)
            try:
                content = site.get(path) if path is not None else None
            except Exception as err:  # a picture that fails to render: say why, keep serving
                self._send(HTTPStatus.INTERNAL_SERVER_ERROR, f"vlnkit view: {err}\n".encode(), ".txt")
                print(f"vlnkit view: error while making {path}: {err}", file=sys.stderr)
                return
            if content is None:
                self._send(HTTPStatus.NOT_FOUND, f"vlnkit view: no such file {self.path}\n".encode(), ".txt")
                return
            self._send(HTTPStatus.OK, content, PurePosixPath(path or "").suffix)

        def _send(self, status: HTTPStatus, body: bytes, suffix: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", TYPES.get(suffix, "text/plain; charset=utf-8"))
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: object) -> None:
            if not quiet:
                super().log_message(format, *args)

    return Handler


def make_server(site: Site, port: int, *, quiet: bool = True) -> ThreadingHTTPServer:
    """A server bound to 127.0.0.1:port (0 picks a free port); a port in use is a ConfigError."""
    try:
        server = ThreadingHTTPServer((HOST, port), _handler(site, quiet))
    except OSError as err:
        _port_error(port, err)
    server.daemon_threads = True
    return server


def check_port(port: int) -> None:
    """Fail early (before data is loaded) when 127.0.0.1:port cannot be listened on."""
    import socket

    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as HTTPServer does
        try:
            probe.bind((HOST, port))
        except OSError as err:
            _port_error(port, err)


def _port_error(port: int, err: OSError) -> NoReturn:
    if err.errno == errno.EADDRINUSE:
        raise ConfigError(f"--port {port}: {HOST}:{port} is already in use (another vlnkit view?); "
                          "pick another port, or --port 0 for a free one") from None
    raise ConfigError(f"--port {port}: cannot listen on {HOST}:{port}: {err.strerror}") from None


def url_of(server: ThreadingHTTPServer) -> str:
    """The address a browser opens."""
    return f"http://{HOST}:{server.server_address[1]}/"
