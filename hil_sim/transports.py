"""Transports other than the in-process virtual bus: the gateway runs as its own process.

- ``udp_multicast``: python-can's UDP multicast bus, ONLY inside a network namespace this tool creates
  (loopback up, a multicast route on it): nothing leaves the machine.
- ``socketcan``: a real (v)can interface, e.g. vcan0 inside the virtme-ng VM (see DEVELOPERS.md).
The simulator runs in real time and exchanges frames with the gateway process over the bus.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import can

from gateway.command import Mode

from .gateway_config import unit_tracking_margins, write_gateway_config
from .priority import niced_command

UDP_GROUP = "239.74.163.2"
SLOWDOWN = 40                  # an emulated VM on a busy host runs the simulator up to this much slower
START_TIMEOUT_S = 600.0        # the gateway's and the simulator's start, until the simulator sees GatewayStatus
ROOT = Path(__file__).resolve().parents[1]
NOMINAL_MARK = "nominal"       # the simulator writes when the vehicle first received a NOMINAL command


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


def run_external(sc, transport: str, channel: str | None = None, log_dir: Path | None = None,
                 kill_after_nominal: float | None = None, restart_after: float = 1.0):
    """Run scenario ``sc`` with the gateway as a separate process on ``transport``; returns RunResult.
    ``kill_after_nominal``: SIGKILL the gateway this many seconds after the vehicle first received a NOMINAL
    command (so a slow start on a busy machine does not decide the outcome) and start a new one
    ``restart_after`` seconds later (its trace shows what the vehicle was commanded meanwhile); no kill if
    the gateway never became NOMINAL (the trace then has no ``killed_at``)."""
    channel = channel or (UDP_GROUP if transport == "udp_multicast" else "vcan0")
    tmp = Path(tempfile.mkdtemp(prefix="fsgw-hil-"))
    cfg = tmp / "gateway.toml"
    # real time across processes: the vehicle tracks within the unit's margins, not exactly as in lock-step
    write_gateway_config(cfg, sc.map_ref, tmp / "secoc.keys", can=(transport, channel),
                         tracking=unit_tracking_margins())
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if transport == "udp_multicast":
        with Netns() as ns:
            return _run_pair(sc, ns.prefix(), cfg, transport, channel, env, tmp, log_dir, kill_after_nominal,
                             restart_after)
    return _run_pair(sc, [], cfg, transport, channel, env, tmp, log_dir, kill_after_nominal, restart_after)


def _started_at(path: Path) -> float:
    """The simulator's start time from its ``started`` file (written atomically), or now if it has none."""
    try:
        return float(path.read_text())
    except (OSError, ValueError):
        return time.monotonic()


def _first_nominal(sim: subprocess.Popen, mark: Path) -> float | None:
    """When the vehicle first received a NOMINAL command (the simulator's marker file), or None if the
    simulator ended without one."""
    while sim.poll() is None:
        try:
            return float(mark.read_text())
        except (OSError, ValueError):
            time.sleep(0.02)
    return None


def _write_atomic(path: Path, text: str) -> None:
    """Write ``path`` so that a reader polling for it never sees it half written."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _scenario_file(sc, tmp: Path) -> Path:
    """The scenario as the simulator process reads it: the object itself (edits such as a longer duration travel)."""
    path = tmp / "scenario.json"
    path.write_text(json.dumps(dataclasses.asdict(sc)))
    return path


def _run_pair(sc, prefix, cfg, transport, channel, env, tmp, log_dir, kill_after_nominal=None, restart_after=1.0):
    from .runner import RunResult

    log_dir = Path(log_dir or tmp)
    gw_log = open(log_dir / "gateway.log", "w")
    prefix = prefix + niced_command()
    gw_cmd = prefix + [sys.executable, "-m", "gateway.cli", "run", "--config", str(cfg)]
    gw = subprocess.Popen(gw_cmd, cwd=ROOT, env=env, stdout=gw_log, stderr=subprocess.STDOUT)
    out = tmp / "result.json"
    started = tmp / "started"
    events = {}
    try:
        sim = subprocess.Popen(prefix + [sys.executable, "-m", "hil_sim.transports", str(_scenario_file(sc, tmp)),
                                         "--transport",
                                         transport, "--channel", channel, "--out", str(out)],
                               cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = None if kill_after_nominal is None else _first_nominal(sim, tmp / NOMINAL_MARK)
        if first is not None:
            time.sleep(max(0.0, first + kill_after_nominal - time.monotonic()))
            gw.kill()                                        # SIGKILL: no clean shutdown of any kind
            gw.wait()
            t0 = _started_at(started)
            events["killed_at"] = time.monotonic() - t0
            time.sleep(restart_after)
            gw = subprocess.Popen(gw_cmd, cwd=ROOT, env=env, stdout=gw_log, stderr=subprocess.STDOUT)
            events["restarted_at"] = time.monotonic() - t0
        deadline = time.monotonic() + START_TIMEOUT_S     # both processes start first (minutes in an emulated VM)
        while not started.exists() and sim.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        try:
            _, err = sim.communicate(timeout=sc.duration * SLOWDOWN + 120)
        except subprocess.TimeoutExpired:
            sim.kill()
            _, err = sim.communicate()
            raise TransportError(f"simulator timed out: {(err or '')[-2000:]}") from None
        if sim.returncode != 0:
            raise TransportError(f"simulator failed: {err[-2000:]}")
    finally:
        gw.terminate()
        try:
            gw.wait(5)
        except subprocess.TimeoutExpired:
            gw.kill()
        gw_log.close()
    d = json.loads(out.read_text())
    trace = d.pop("trace", None) or {}
    trace.update(events)
    return RunResult(**d, trace=trace)


def simulate_on_bus(scenario_name: str, transport: str, channel: str, out: Path) -> int:
    """The simulator side (runs inside the namespace / VM): waits for the gateway, then runs in real time."""
    from .runner import run_scenario
    from .scenario import load_scenario, parse_scenario

    p = Path(scenario_name)
    sc = parse_scenario(json.loads(p.read_text()), p.stem) if p.suffix == ".json" else load_scenario(scenario_name)
    bus = bus_for(transport, channel)
    t0 = time.monotonic()
    while time.monotonic() - t0 < START_TIMEOUT_S:        # the gateway is up when it sends GatewayStatus
        m = bus.recv(timeout=0.5)
        if m is not None and m.arbitration_id == 0x220:
            break
    else:
        raise TransportError(f"no GatewayStatus from the gateway process within {START_TIMEOUT_S:.0f} s")
    _write_atomic(out.parent / "started", repr(time.monotonic()))   # CLOCK_MONOTONIC is system-wide
    mark = out.parent / NOMINAL_MARK

    def on_cycle(_gw, _now: float, cmd: tuple) -> None:
        if cmd[0] == int(Mode.NOMINAL) and not mark.exists():
            _write_atomic(mark, repr(time.monotonic()))

    r = run_scenario(sc, gateway=True, realtime=True, bus_pair=(None, bus), external_gateway=True, record=True,
                     on_cycle=on_cycle)
    bus.shutdown()
    row = r.row()
    row["trace"] = {"t": r.trace["t"], "mode": r.trace["mode"], "cmd_t": r.trace.get("cmd_t", []),
                    "cmd_mode": r.trace.get("cmd_mode", [])}
    out.write_text(json.dumps(row, default=str))
    return 0


def _simulator_main(argv: list[str] | None = None) -> int:
    """The simulator side of an external run (``python -m hil_sim.transports``), started by run_external."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hil_sim.transports")
    ap.add_argument("scenario", help="a library name, a scenario TOML, or the JSON that run_external writes")
    ap.add_argument("--transport", required=True)
    ap.add_argument("--channel", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    return simulate_on_bus(a.scenario, a.transport, a.channel, Path(a.out))


if __name__ == "__main__":
    sys.exit(_simulator_main())
