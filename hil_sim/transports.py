"""Transports other than the in-process virtual bus: the gateway runs as its own process.

- ``udp_multicast``: python-can's UDP multicast bus, ONLY inside a network namespace this tool creates
  (loopback up, a multicast route on it): nothing leaves the machine.
- ``socketcan``: a real (v)can interface, e.g. vcan0 inside the virtme-ng VM (see DEVELOPERS.md).
The simulator runs in real time and exchanges frames with the gateway process over the bus.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import can

UDP_GROUP = "239.74.163.2"
ROOT = Path(__file__).resolve().parents[1]


class TransportError(RuntimeError):
    pass


class Netns:
    """A private network namespace with multicast on loopback (needs root and iproute2)."""

    def __init__(self) -> None:
        self.name = f"fsgw-hil-{uuid.uuid4().hex[:8]}"

    def __enter__(self) -> "Netns":
        if os.geteuid() != 0:
            raise TransportError("udp_multicast needs a network namespace: run as root")
        for cmd in (["ip", "netns", "add", self.name],
                    ["ip", "-n", self.name, "link", "set", "lo", "up"],
                    ["ip", "-n", self.name, "link", "set", "lo", "multicast", "on"],
                    ["ip", "-n", self.name, "route", "add", "224.0.0.0/4", "dev", "lo"]):
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                self.__exit__(None, None, None)
                raise TransportError(f"{' '.join(cmd)}: {r.stderr.strip()}")
        return self

    def prefix(self) -> list[str]:
        return ["ip", "netns", "exec", self.name]

    def __exit__(self, *exc) -> None:
        subprocess.run(["ip", "netns", "delete", self.name], capture_output=True)


def bus_for(transport: str, channel: str | None) -> can.BusABC:
    if transport == "udp_multicast":
        return can.Bus(interface="udp_multicast", channel=channel or UDP_GROUP, fd=True, ignore_config=True)
    if transport == "socketcan":
        return can.Bus(interface="socketcan", channel=channel or "vcan0", fd=True, receive_own_messages=False,
                       ignore_config=True)
    raise TransportError(f"unknown transport {transport!r}")


def _gateway_config(transport: str, channel: str, map_name: str, path: Path) -> None:
    path.write_text(f'vehicle_id = "hil"\n[can]\ninterface = "{transport}"\nchannel = "{channel}"\nfd = true\n'
                    f'[map]\npath = "sample:{map_name}"\n[zenoh]\nenabled = false\n')
    os.chmod(path, 0o644)


def run_external(sc, transport: str, channel: str | None = None, log_dir: Path | None = None):
    """Run scenario ``sc`` with the gateway as a separate process on ``transport``; returns RunResult."""
    channel = channel or (UDP_GROUP if transport == "udp_multicast" else "vcan0")
    tmp = Path(tempfile.mkdtemp(prefix="fsgw-hil-"))
    cfg = tmp / "gateway.toml"
    _gateway_config(transport, channel, sc.map, cfg)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if transport == "udp_multicast":
        with Netns() as ns:
            return _run_pair(sc, ns.prefix(), cfg, transport, channel, env, tmp, log_dir)
    return _run_pair(sc, [], cfg, transport, channel, env, tmp, log_dir)


def _run_pair(sc, prefix, cfg, transport, channel, env, tmp, log_dir):
    from .runner import RunResult

    log_dir = Path(log_dir or tmp)
    gw_log = open(log_dir / "gateway.log", "w")
    gw = subprocess.Popen(prefix + [sys.executable, "-m", "gateway.cli", "run", "--config", str(cfg)],
                          cwd=ROOT, env=env, stdout=gw_log, stderr=subprocess.STDOUT)
    out = tmp / "result.json"
    try:
        sim = subprocess.run(prefix + [sys.executable, "-m", "hil_sim.cli", "_sim", sc.name if not
                                       Path(sc.name).exists() else sc.name, "--transport", transport,
                                       "--channel", channel, "--out", str(out)],
                             cwd=ROOT, env=env, capture_output=True, text=True, timeout=sc.duration * 4 + 120)
        if sim.returncode != 0:
            raise TransportError(f"simulator failed: {sim.stderr[-2000:]}")
    finally:
        gw.terminate()
        try:
            gw.wait(5)
        except subprocess.TimeoutExpired:
            gw.kill()
        gw_log.close()
    d = json.loads(out.read_text())
    d.pop("trace", None)
    return RunResult(**d, trace={})


def simulate_on_bus(scenario_name: str, transport: str, channel: str, out: Path) -> int:
    """The simulator side (runs inside the namespace / VM): waits for the gateway, then runs in real time."""
    from .runner import run_scenario
    from .scenario import load_scenario

    sc = load_scenario(scenario_name)
    bus = bus_for(transport, channel)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:                     # the gateway is up when it sends GatewayStatus
        m = bus.recv(timeout=0.5)
        if m is not None and m.arbitration_id == 0x220:
            break
    else:
        raise TransportError("no GatewayStatus from the gateway process within 60 s")
    r = run_scenario(sc, gateway=True, realtime=True, bus_pair=(None, bus), external_gateway=True)
    bus.shutdown()
    out.write_text(json.dumps(r.row(), default=str))
    return 0
