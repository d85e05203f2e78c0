"""Security evidence: Zenoh diagnostics are loopback-only by default (refused from another host, here a
network namespace of our own on a veth pair), the gateway offers nothing on Zenoh that changes its
behaviour, the optional TLS endpoint works with a self-signed certificate and refuses peers that do not
trust it, and configuration and map files from untrusted places are refused."""

from __future__ import annotations

import ast
import contextlib
import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from gateway.config import ConfigError, ZenohConfig, parse_config
from gateway.resources import load_config, road_map
from gateway.dash.source import viewer_config
from gateway.diagnostics import Diagnostics

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def publishing(vid: str, zc: ZenohConfig):
    """The gateway's diagnostics publisher on ``zc``, publishing a cycle record every 50 ms until the block ends
    (however long a busy machine makes the probes inside it take)."""
    d = Diagnostics(vid, zc)
    d.start()
    assert d.ready.wait(10)
    done = threading.Event()

    def loop() -> None:
        i = 0
        while not done.wait(0.05):
            d.publish("cycle", {"cycle": i, "t": float(i), "mode": "NOMINAL"})
            i += 1

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    try:
        yield d
    finally:
        done.set()
        t.join()
        d.stop()


class VethNetns:
    """A namespace "remote" joined to the host by a veth pair: host 10.231.<n>.1, remote 10.231.<n>.2."""

    def __init__(self) -> None:
        tag = uuid.uuid4().hex[:6]
        self.ns, self.host_if, self.peer_if = f"fsgw-sec-{tag}", f"fsh{tag}", f"fsp{tag}"
        self.net = 10 + int(tag[:2], 16) % 200
        self.host_ip, self.peer_ip = f"10.231.{self.net}.1", f"10.231.{self.net}.2"

    def __enter__(self):
        assert os.geteuid() == 0, "this test creates a network namespace and a veth pair: it needs root"
        for cmd in (["ip", "netns", "add", self.ns],
                    ["ip", "link", "add", self.host_if, "type", "veth", "peer", "name", self.peer_if],
                    ["ip", "link", "set", self.peer_if, "netns", self.ns],
                    ["ip", "addr", "add", f"{self.host_ip}/24", "dev", self.host_if],
                    ["ip", "link", "set", self.host_if, "up"],
                    ["ip", "-n", self.ns, "addr", "add", f"{self.peer_ip}/24", "dev", self.peer_if],
                    ["ip", "-n", self.ns, "link", "set", self.peer_if, "up"],
                    ["ip", "-n", self.ns, "link", "set", "lo", "up"]):
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode:
                self.__exit__()
                raise AssertionError(f"{' '.join(cmd)}: {r.stderr}")
        return self

    def __exit__(self, *exc) -> None:
        subprocess.run(["ip", "link", "del", self.host_if], capture_output=True)
        subprocess.run(["ip", "netns", "del", self.ns], capture_output=True)

    def run(self, code: str, timeout: float = 60) -> dict:
        p = subprocess.run(["ip", "netns", "exec", self.ns, sys.executable, "-c", textwrap.dedent(code)],
                           capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert p.returncode == 0, p.stderr[-3000:]
        return json.loads(p.stdout.strip().splitlines()[-1])


REMOTE_PROBE = """
import json, socket, time, zenoh
from gateway.dash.source import viewer_config
ep = "{ep}"
host, port = ep.split("/")[1].rsplit(":", 1)
s = socket.socket(); s.settimeout(3)
tcp = s.connect_ex((host, int(port))); s.close()
got = []
sess = zenoh.open(viewer_config([ep]))
sub = sess.declare_subscriber("fsgw/**", lambda x: got.append(1))
end = time.monotonic() + {wait}
while time.monotonic() < end and not ({until_first} and got):
    time.sleep(0.05)
sess.close()
print(json.dumps({{"tcp_errno": tcp, "samples": len(got)}}))
"""


def test_zenoh_default_is_loopback_only_and_refused_from_another_host():
    port = free_port()
    cfg = parse_config({})
    assert cfg.zenoh.listen == ("tcp/127.0.0.1:7447",) and not cfg.zenoh.allow_remote
    with pytest.raises(ConfigError, match="not a loopback address"):
        parse_config({"zenoh": {"listen": ["tcp/0.0.0.0:7447"]}})
    with VethNetns() as net:
        with publishing("sec", ZenohConfig(True, (f"tcp/127.0.0.1:{port}",), (), 64)):
            # the gateway's port, from the other host: refused at TCP level, no sample through Zenoh in 5 s
            res = net.run(REMOTE_PROBE.format(ep=f"tcp/{net.host_ip}:{port}", wait=5.0, until_first=False))
            print("remote, default config:", res)
            assert res["tcp_errno"] != 0 and res["samples"] == 0
            # the same port on loopback of the host works (the probe is able to see samples)
            assert _subscribe(f"tcp/127.0.0.1:{port}", None, 30.0, until_first=True), \
                "no sample on loopback: the probe could not tell refusal from silence"
        # control: explicitly allowed remote listening IS reachable from the other host
        port2 = free_port()
        zc = parse_config({"zenoh": {"listen": [f"tcp/{net.host_ip}:{port2}"], "allow_remote": True}}).zenoh
        with publishing("sec2", zc):
            res2 = net.run(REMOTE_PROBE.format(ep=f"tcp/{net.host_ip}:{port2}", wait=30.0, until_first=True))
            print("remote, allow_remote:", res2)
            assert res2["tcp_errno"] == 0 and res2["samples"] > 0


def test_the_gateway_declares_no_subscriber_or_queryable_and_ignores_zenoh_input():
    # statically: the gateway's Zenoh code only declares publishers and a liveliness token
    src = (ROOT / "gateway" / "diagnostics.py").read_text()
    calls = {n.func.attr for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Call) and
             isinstance(n.func, ast.Attribute) and n.func.attr.startswith("declare_")}
    assert calls == {"declare_publisher", "declare_token"}, calls
    for path in (ROOT / "gateway").glob("*.py"):          # and nothing else in the process talks Zenoh back
        assert "declare_subscriber" not in path.read_text() and "declare_queryable" not in path.read_text(), path
    # dynamically: queries get no reply, puts on its keys change nothing, the gateway keeps going
    from tests.gateway.harness import Loop

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    d = Diagnostics("ego", ZenohConfig(True, (ep,), (), 64))
    d.start()
    assert d.ready.wait(10)
    lp = Loop(accel=0.3)
    lp.gw.diag = d.publish
    s = zenoh.open(viewer_config([ep]))
    try:
        time.sleep(0.5)
        lp.run(10)
        before = lp.commands[-1]["Mode"]
        replies = list(s.get("fsgw/**", timeout=2.0))
        for key in ("fsgw/ego/diag/cycle", "fsgw/ego/cmd", "fsgw/ego/config", "fsgw/ego/alive", "fsgw/ego/**"):
            for body in (b"{}", b'{"mode": "FAILSAFE"}', b"stop", b"\x00" * 1024):
                try:
                    s.put(key, body)
                except zenoh.ZError:
                    pass
        time.sleep(0.5)
        lp.run(10)
        assert replies == [], [str(r) for r in replies]
        assert before == 1 and [c["Mode"] for c in lp.commands[-10:]] == [1] * 10
    finally:
        s.close()
        d.stop()
        lp.close()


def _certs(tmp: Path) -> dict:
    """A self-signed CA and a server certificate for localhost (openssl)."""
    def run(*a):
        subprocess.run(["openssl", *a], check=True, capture_output=True, cwd=tmp)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=fsgw test CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "key.pem", "-out", "srv.csr", "-subj", "/CN=localhost")
    (tmp / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("x509", "-req", "-in", "srv.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial", "-out",
        "cert.pem", "-days", "2", "-extfile", "ext.cnf")
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "other-key.pem", "-out", "other-ca.pem",
        "-days", "2", "-subj", "/CN=someone else")
    return {k: str(tmp / f) for k, f in (("ca", "ca.pem"), ("cert", "cert.pem"), ("key", "key.pem"),
                                         ("other_ca", "other-ca.pem"))}


def _subscribe(ep: str, root_ca: str | None, seconds: float = 3.0, until_first: bool = False) -> int:
    """Samples received from ``ep`` in ``seconds`` (or until the first one, with ``until_first``)."""
    got = []
    try:
        s = zenoh.open(viewer_config([ep], root_ca=root_ca))
    except zenoh.ZError:
        return 0
    s.declare_subscriber("fsgw/**", lambda x: got.append(1))
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (until_first and got):
        time.sleep(0.05)
    s.close()
    return len(got)


def test_tls_endpoint_with_a_self_signed_certificate(tmp_path):
    c = _certs(tmp_path)
    port = free_port()
    ep = f"tls/localhost:{port}"
    cfg_file = tmp_path / "fsgw.toml"
    cfg_file.write_text(textwrap.dedent(f"""\
        [zenoh]
        listen = ["{ep}"]
        [zenoh.tls]
        certificate = "{c['cert']}"
        private_key = "{c['key']}"
        """))
    cfg_file.chmod(0o600)
    with publishing("tls", load_config(cfg_file).zenoh):
        trusted = _subscribe(ep, c["ca"], 30.0, until_first=True)
        untrusted = _subscribe(ep, c["other_ca"])
        plain = _subscribe(f"tcp/127.0.0.1:{port}", None)
        print(f"TLS: trusting peer got {trusted} samples, other CA {untrusted}, plain TCP {plain}")
        assert trusted > 0 and untrusted == 0 and plain == 0
    with pytest.raises(ConfigError, match="needs zenoh.tls.certificate"):
        parse_config({"zenoh": {"listen": [ep]}})


def test_config_and_map_files_from_untrusted_places_are_refused(tmp_path):
    good = tmp_path / "ok"
    good.mkdir(mode=0o755)
    good.chmod(0o755)
    mp = good / "map.json"
    mp.write_text((ROOT / "verifier" / "maps" / "straight_2lane_shoulder.json").read_text())
    mp.chmod(0o644)
    cfg = good / "fsgw.toml"
    cfg.write_text(f'[map]\npath = "{mp}"\n')
    cfg.chmod(0o644)
    road_map(load_config(cfg))                                   # trusted: fine
    cfg.chmod(0o666)
    with pytest.raises(ConfigError, match="world-writable configuration"):
        load_config(cfg)
    cfg.chmod(0o644)
    mp.chmod(0o666)
    with pytest.raises(ConfigError, match="world-writable road map"):
        road_map(load_config(cfg))
    mp.chmod(0o644)
    bad_dir = tmp_path / "open"
    bad_dir.mkdir()
    bad_dir.chmod(0o777)                                         # anyone may replace files here
    cfg2 = bad_dir / "fsgw.toml"
    cfg2.write_text("")
    cfg2.chmod(0o644)
    with pytest.raises(ConfigError, match="world-writable directory"):
        load_config(cfg2)
    sticky = tmp_path / "sticky"
    sticky.mkdir()
    sticky.chmod(0o1777)                                         # like /tmp: only the owner may replace
    cfg3 = sticky / "fsgw.toml"
    cfg3.write_text("")
    cfg3.chmod(0o644)
    load_config(cfg3)
    out = subprocess.run([sys.executable, "-m", "gateway.cli", "check-config", str(cfg2)], capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 2 and "world-writable directory" in out.stderr
