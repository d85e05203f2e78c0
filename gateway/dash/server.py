"""``fsgw dash``: a small web server streaming the fleet's diagnostics to a single page (server-sent events).

Every asset is served from the package (no build step, no CDN). Binds 127.0.0.1 by default (another
address is logged as a warning: anyone who reaches it sees the fleet). Read-only: the only routes are GETs
of the page, its assets, the fleet snapshot, a vehicle's lanes and the event stream; nothing here talks
back to a gateway. A request whose Host header names neither an IP address, localhost nor an allowed host
name is refused (403), so a web page cannot reach the dashboard through DNS rebinding.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlparse

from ..config import is_loopback_endpoint
from .store import FleetStore

log = logging.getLogger("fsgw.dash")
MAX_CLIENTS = 16
ASSETS = {"/": ("index.html", "text/html; charset=utf-8"),
          "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/dash.js": ("dash.js", "text/javascript; charset=utf-8"),
          "/dash.css": ("dash.css", "text/css; charset=utf-8")}
HEADERS = {"Content-Security-Policy": "default-src 'self'; img-src 'self' data:; style-src 'self'",
           "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer", "Cache-Control": "no-store"}


def _asset(name: str) -> bytes:
    return resources.files("gateway.dash").joinpath("static", name).read_bytes()


class DashServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, addr: tuple[str, int], store: FleetStore, interval: float = 0.25,
                 allowed_hosts: tuple[str, ...] = ()) -> None:
        super().__init__(addr, _Handler)
        self.store = store
        self.interval = interval
        self.allowed_hosts = frozenset(h.lower() for h in allowed_hosts) | {"localhost"}
        self.stopping = threading.Event()
        self.clients = threading.BoundedSemaphore(MAX_CLIENTS)
        if not is_loopback_endpoint(f"tcp/{addr[0]}:{addr[1]}"):
            log.warning("fsgw dash listens on %s, not a loopback address: anyone who reaches it sees the fleet's "
                        "diagnostics (no authentication)", addr[0])

    def host_allowed(self, header: str | None) -> bool:
        """The Host header names an IP address, localhost or an allowed host name (not a rebound name)."""
        if not header:
            return False
        name = header[1:header.find("]")] if header.startswith("[") else header.rsplit(":", 1)[0]
        try:
            ipaddress.ip_address(name)
            return True
        except ValueError:
            return name.lower() in self.allowed_hosts

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def stop(self) -> None:
        self.stopping.set()
        self.shutdown()
        self.server_close()


class _Handler(BaseHTTPRequestHandler):
    server: DashServer
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt: str, *args) -> None:      # quiet: one line per request at debug level
        log.debug("%s " + fmt, self.address_string(), *args)

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        for k, v in HEADERS.items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, doc) -> None:
        self._send(HTTPStatus.OK, json.dumps(doc, allow_nan=False, default=str).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 - the http.server API
        url = urlparse(self.path)
        if not self.server.host_allowed(self.headers.get("Host")):
            self._send(HTTPStatus.FORBIDDEN, b"host not allowed (fsgw dash --allow-host NAME)", "text/plain")
        elif url.path in ASSETS:
            name, ctype = ASSETS[url.path]
            self._send(HTTPStatus.OK, _asset(name), ctype)
        elif url.path == "/api/fleet":
            self._json(self.server.store.snapshot(detail=True))
        elif url.path == "/api/map":
            vid = parse_qs(url.query).get("vid", [""])[0]
            doc = self.server.store.lanes(vid)
            if doc is None:
                self._send(HTTPStatus.NOT_FOUND, b"unknown vehicle", "text/plain")
            else:
                self._json(doc)
        elif url.path == "/events":
            self._events()
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found", "text/plain")

    def _events(self) -> None:
        if not self.server.clients.acquire(blocking=False):
            self._send(HTTPStatus.SERVICE_UNAVAILABLE, b"too many viewers", "text/plain")
            return
        try:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.close_connection = True
            self.wfile.write(b"retry: 1000\n\n")
            while not self.server.stopping.is_set():
                body = json.dumps(self.server.store.snapshot(detail=True), allow_nan=False, default=str)
                self.wfile.write(b"event: fleet\ndata: " + body.encode() + b"\n\n")
                self.wfile.flush()
                self.server.stopping.wait(self.server.interval)
        except (BrokenPipeError, ConnectionResetError, TimeoutError, OSError, ValueError):
            pass                                     # the viewer went away, or the stopping server closed it
        finally:
            self.server.clients.release()


def parse_listen(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"--listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8765")
    return host.strip("[]"), int(port)
