"""The dashboard's HTTP server: the Host header check (DNS rebinding) and the warning off loopback."""

from __future__ import annotations

import http.client
import logging
import threading

import pytest

from gateway.dash.server import DashServer
from gateway.dash.store import FleetStore


@pytest.fixture
def server():
    srv = DashServer(("127.0.0.1", 0), FleetStore(), allowed_hosts=("dash.example.org",))
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    yield srv
    srv.stop()


def _get(srv: DashServer, host: str | None, path: str = "/api/fleet") -> int:
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=5)
    conn.putrequest("GET", path, skip_host=True)
    if host is not None:
        conn.putheader("Host", host)
    conn.endheaders()
    status = conn.getresponse().status
    conn.close()
    return status


@pytest.mark.parametrize("host, status", [
    ("127.0.0.1:8765", 200), ("localhost:8765", 200), ("LOCALHOST", 200), ("[::1]:8765", 200),
    ("10.0.0.2:8765", 200), ("dash.example.org:8765", 200),
    ("attacker.example.com:8765", 403), ("127.0.0.1.attacker.example.com", 403), (None, 403),
])
def test_host_header_is_checked(server, host, status):
    assert _get(server, host) == status
    assert _get(server, host, "/") == status


def test_a_non_loopback_listener_is_warned_about(caplog):
    with caplog.at_level(logging.WARNING, logger="fsgw.dash"):
        srv = DashServer(("0.0.0.0", 0), FleetStore())
        srv.server_close()
    assert any("not a loopback address" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fsgw.dash"):
        DashServer(("127.0.0.1", 0), FleetStore()).server_close()
    assert not caplog.records
