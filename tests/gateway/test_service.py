"""Configuration, CLI, sd_notify, Zenoh diagnostics and the systemd unit."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gateway.app import Gateway
from gateway.config import CanConfig, Config, ConfigError, ZenohConfig, parse_config
from gateway.resources import load_config, road_map, secoc_of

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------ configuration
@pytest.mark.parametrize("doc, key", [
    ({"cycle": {"period_ms": 50, "budget_ms": 60}}, "cycle.budget_ms"),
    ({"cycle": {"period_ms": "fast"}}, "cycle.period_ms"),
    ({"can": {"interface": "pcan"}}, "can.interface"),
    ({"can": {"fd": "yes"}}, "can.fd"),
    ({"can": {"bitrate": 500000}}, "can: unknown key"),
    ({"timeouts": {"ego_state_ms": -1}}, "timeouts.ego_state_ms"),
    ({"zenoh": {"listen": "tcp/127.0.0.1:7447"}}, "zenoh.listen"),
    ({"zenoh": {"listen": ["localhost"]}}, "zenoh: endpoint"),
    ({"vehicle_id": "ego/1"}, "vehicle_id"),
    ({"verifier": {"vehicle": {"length": -4}}}, "length"),
    ({"verifier": {"vehicle": {"lenght": 4}}}, "lenght"),
    ({"colour": 1}, "unknown key"),
    ({"command": {"accel_lookahead_ms": -5}}, "command.accel_lookahead_ms"),
])
def test_config_errors_name_the_key(doc, key):
    with pytest.raises(ConfigError, match=key):
        parse_config(doc)


def test_config_file_and_check_config(tmp_path):
    p = tmp_path / "fsgw.toml"
    p.write_text('vehicle_id = "car7"\n[map]\npath = "sample:curved_3lane"\n[cycle]\nperiod_ms = 40\nbudget_ms = 25\n')
    os.chmod(p, 0o644)
    cfg = load_config(p)
    assert cfg.vehicle_id == "car7" and cfg.period_s == pytest.approx(0.04) and cfg.budget_s == pytest.approx(0.025)
    out = subprocess.run([sys.executable, "-m", "gateway.cli", "check-config", str(p)], capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 0 and "OK" in out.stdout and "curved_3lane" in out.stdout
    os.chmod(p, 0o666)
    with pytest.raises(ConfigError, match="world-writable"):
        load_config(p)
    bad = tmp_path / "bad.toml"
    bad.write_text("[cycle]\nperiod_ms = 10\nbudget_ms = 20\n")
    out = subprocess.run([sys.executable, "-m", "gateway.cli", "check-config", str(bad)], capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 2 and "cycle.budget_ms" in out.stderr


def test_command_lookaheads_from_the_config_reach_the_command():
    """command.accel_lookahead_ms / curvature_lookahead_ms: the feed-forward samples the trajectory that far
    ahead (an acceleration step 0.16 s ahead is commanded with 175 ms, not with 150 ms)."""
    import numpy as np

    from gateway.command import ActiveTrajectory, CommandLaw, sample_command
    from verifier import Trajectory

    cfg = parse_config({"command": {"accel_lookahead_ms": 175, "curvature_lookahead_ms": 100}})
    assert (cfg.command.accel_lookahead, cfg.command.curvature_lookahead) == (0.175, 0.1)
    assert (Config().command.accel_lookahead, Config().command.curvature_lookahead) == (0.175, 0.125)
    n = 50
    t = 0.01 * np.arange(n)
    a = np.where(t >= 0.16, -6.0, 0.0)
    k = np.where(t >= 0.11, 0.02, 0.0)
    act = ActiveTrajectory(Trajectory(0.0, 0.01, 10.0 * t, np.zeros(n), np.zeros(n), np.full(n, 10.0), a, k), n, 1,
                           0.0)
    c = sample_command(act, 0.0, None, cfg.command_law())
    assert c.accel == pytest.approx(-6.0) and c.curvature == pytest.approx(0.0)
    c = sample_command(act, 0.0, None, CommandLaw(accel_lookahead=0.15, curvature_lookahead=0.125))
    assert c.accel == pytest.approx(0.0) and c.curvature == pytest.approx(0.02)


def test_example_config_is_valid_with_its_map(tmp_path):
    from gateway.secoc import Keys, write_keys

    write_keys(tmp_path / "secoc.keys", Keys.generate())            # what `fsgw keygen` writes
    text = (ROOT / "systemd" / "fsgw.toml").read_text()
    cfg = tmp_path / "fsgw.toml"
    cfg.write_text(text.replace('key_file = "/etc/fsgw/secoc.keys"', f'key_file = "{tmp_path / "secoc.keys"}"'))
    loaded = load_config(cfg)
    assert road_map(loaded).lanes and loaded.secoc.enabled and secoc_of(loaded.secoc) is not None


# ------------------------------------------------------------------ sd_notify
def _notify_socket(tmp_path):
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(0.05)
    return s, path


def _collect(sock, seconds):
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            out.append((time.monotonic(), sock.recv(4096).decode()))
        except socket.timeout:
            pass
    return out


def _service_thread(tmp_path, monkeypatch, channel: str, step):
    """run_service on a virtual bus in a thread (not started), its sd_notify socket (watchdog every
    0.2 s) and its stop event; every cycle goes through ``step(real_step, gateway, now)``."""
    from gateway import service

    sock, path = _notify_socket(tmp_path)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "400000")            # ping every 0.2 s
    real_step = Gateway.step
    monkeypatch.setattr(Gateway, "step", lambda self, now=None: step(real_step, self, now))
    stop = threading.Event()
    cfg = Config(zenoh=ZenohConfig(enabled=False), can=CanConfig("virtual", channel))
    return sock, stop, threading.Thread(target=service.run_service, args=(cfg, stop), daemon=True)


def test_sd_notify_ready_watchdog_and_stall(tmp_path, monkeypatch):
    stall = threading.Event()

    def step(real_step, gw, now):
        while stall.is_set():
            time.sleep(0.01)
        return real_step(gw, now)

    sock, stop, th = _service_thread(tmp_path, monkeypatch, "fsgw-notify", step)
    th.start()
    msgs = []
    end = time.monotonic() + 20.0                             # start-up (map, routes) until READY=1
    while time.monotonic() < end and not any("READY=1" in m for _, m in msgs):
        msgs += _collect(sock, 0.05)
    ready = [t for t, m in msgs if "READY=1" in m]
    assert ready, msgs
    msgs = _collect(sock, 1.4)                                # the rate after start-up
    pings = [t for t, m in msgs if m == "WATCHDOG=1"]
    assert 5 <= len(pings) <= 9                               # ~ every 0.2 s over 1.4 s
    assert max(np.diff(pings)) < 0.35
    stall.set()                                               # the control loop hangs
    time.sleep(0.1)
    stalled = [m for _, m in _collect(sock, 0.8) if m == "WATCHDOG=1"]
    assert stalled == []
    stall.clear()
    resumed = [m for _, m in _collect(sock, 0.8) if m == "WATCHDOG=1"]
    assert resumed
    stop.set()
    th.join(2)
    assert any("STOPPING=1" in m for _, m in _collect(sock, 0.3))


def test_a_cycle_that_raises_is_logged_and_the_service_goes_on(tmp_path, monkeypatch, caplog):
    """A cycle that raises ends neither the service nor its pings for good: it is logged, counted in
    the status line, sends no WATCHDOG=1 of its own, and the next cycles run."""
    calls = []

    def step(real_step, gw, now):
        calls.append(now)
        if len(calls) in (3, 4):
            raise RuntimeError("injected cycle failure")
        return real_step(gw, now)

    sock, stop, th = _service_thread(tmp_path, monkeypatch, "fsgw-errors", step)
    with caplog.at_level("ERROR", logger="fsgw"):
        th.start()
        msgs = []
        end = time.monotonic() + 20.0
        while time.monotonic() < end and len(calls) < 130:      # past the first 5 s status line
            msgs += _collect(sock, 0.1)
        stop.set()
        th.join(2)
    assert len(calls) >= 130 and not th.is_alive()
    failed = [r for r in caplog.records if r.getMessage() == "cycle failed"]
    assert len(failed) == 2 and "injected cycle failure" in (failed[0].exc_text or "")
    status = [m for _, m in msgs if "STATUS=" in m and "cycle errors" in m]
    assert status and "cycle errors 2" in status[-1]
    assert any(m == "WATCHDOG=1" for _, m in msgs)


def test_sigterm_stops_the_service_within_a_second(tmp_path):
    sock, path = _notify_socket(tmp_path)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[can]\ninterface = "virtual"\nchannel = "fsgw-sig"\n[zenoh]\nenabled = false\n')
    env = dict(os.environ, NOTIFY_SOCKET=path)
    log = tmp_path / "service.log"             # a file, not a pipe nobody drains while it runs
    with open(log, "wb") as out:
        p = subprocess.Popen([sys.executable, "-m", "gateway.cli", "run", "--config", str(cfg)], cwd=ROOT, env=env,
                             stdout=out, stderr=subprocess.STDOUT)
    try:
        msgs = []
        end = time.monotonic() + 30
        while time.monotonic() < end and not any("READY=1" in m for _, m in msgs):
            msgs += _collect(sock, 0.2)
        assert any("READY=1" in m for _, m in msgs), log.read_text() if p.poll() is not None else msgs
        t = time.monotonic()
        p.send_signal(signal.SIGTERM)
        rc = p.wait(5)
        assert time.monotonic() - t < 1.0
        assert rc == 0
        assert any("STOPPING=1" in m for _, m in _collect(sock, 0.2))
    finally:
        if p.poll() is None:
            p.kill()


# ------------------------------------------------------------------ systemd unit
def _unit_with_real_exec(tmp_path):
    text = (ROOT / "systemd" / "fsgw.service").read_text()
    text = text.replace("ExecStart=/opt/fsgw/bin/fsgw", f"ExecStart={sys.executable} -m gateway.cli")
    p = tmp_path / "fsgw.service"
    p.write_text(text)
    return p


def test_systemd_unit_verifies_and_is_hardened(tmp_path):
    if shutil.which("systemd-analyze") is None:          # the test installs what it needs (CI runs as root)
        subprocess.run(["apt-get", "install", "-y", "-qq", "systemd"], capture_output=True,
                       env=dict(os.environ, DEBIAN_FRONTEND="noninteractive"))
    assert shutil.which("systemd-analyze"), "systemd-analyze is needed and could not be installed"
    unit = _unit_with_real_exec(tmp_path)
    out = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout == "" and out.stderr == "", out.stdout + out.stderr
    sec = subprocess.run(["systemd-analyze", "security", "--offline=true", str(unit)], capture_output=True,
                         text=True)
    line = [x for x in sec.stdout.splitlines() if "Overall exposure level" in x][0]
    score = float(line.split(":")[1].split()[0])
    print(f"systemd-analyze security: {score}")
    assert score <= 2.0
    text = unit.read_text()
    for key in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "User=fsgw", "CapabilityBoundingSet=\n"):
        assert key in text
    from hil_sim.priority import GATEWAY_NICE             # the process tests run the gateway as deployed
    assert f"Nice={GATEWAY_NICE}\n" in text


# ------------------------------------------------------------------ Zenoh diagnostics
def _free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _subscriber(endpoint, got, live):
    import zenoh

    from gateway.diagnostics import zenoh_config

    sess = zenoh.open(zenoh_config(ZenohConfig(True, (), (endpoint,))))
    sub = sess.declare_subscriber("fsgw/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
    lsub = sess.liveliness().declare_subscriber("fsgw/*/alive", lambda s: live.append((str(s.key_expr),
                                                                                       str(s.kind))), history=True)
    return sess, sub, lsub


def test_zenoh_diagnostics_schema_and_liveliness():
    from .harness import Loop, static

    port = _free_port()
    ep = f"tcp/127.0.0.1:{port}"
    zc = ZenohConfig(True, (ep,), ())
    from gateway.diagnostics import Diagnostics

    diag = Diagnostics("veh-test", zc)
    diag.start()
    assert diag.ready.wait(5)
    got, live = [], []
    sess, sub, lsub = _subscriber(ep, got, live)
    end = time.monotonic() + 30.0                     # connected to the publisher (slow on a busy machine)
    while not sess.info.peers_zid() and time.monotonic() < end:
        time.sleep(0.05)
    assert sess.info.peers_zid(), "the subscriber never connected to the diagnostics publisher"
    lp = Loop(accel=1.0, obstacles=[static(150.0, 0.0)])
    lp.gw.diag = diag.publish
    try:
        lp.run(30)
        end = time.monotonic() + 30.0                 # the samples in flight arrive
        while sum(k.endswith("/cycle") for k, _ in got) < 30 and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        lp.close()
    keys = {k for k, _ in got}
    assert {"fsgw/veh-test/diag/cycle", "fsgw/veh-test/diag/status", "fsgw/veh-test/diag/trajectory",
            "fsgw/veh-test/diag/objects"} <= keys
    cyc = [json.loads(b) for k, b in got if k.endswith("/cycle")]
    assert len(cyc) >= 25
    for field in ("cycle", "t", "mode", "verdict", "reason", "time_to_react", "faults", "stages_ms", "cycle_ms",
                  "input_age_ms", "vehicle_id", "schema"):
        assert field in cyc[-1]
    assert cyc[-1]["mode"] == "NOMINAL" and "prediction" in cyc[-1]["stages_ms"]
    st = json.loads([b for k, b in got if k.endswith("/status")][-1])
    for field in ("uptime_s", "cycles", "deadline_misses", "interventions", "faults", "rejected"):
        assert field in st
    tr = json.loads([b for k, b in got if k.endswith("/trajectory")][-1])
    assert len(tr["x"]) == len(tr["v"]) and 0 <= tr["failsafe_start_index"] < len(tr["x"])
    ob = json.loads([b for k, b in got if k.endswith("/objects")][-1])
    assert ob["count"] == 1 and ob["objects"][0]["class"] == "STATIC" and abs(ob["objects"][0]["x"] - 150.0) < 0.05
    assert ("fsgw/veh-test/alive", "SampleKind.PUT") in live
    diag.stop()
    end = time.monotonic() + 30.0
    while ("fsgw/veh-test/alive", "SampleKind.DELETE") not in live and time.monotonic() < end:
        time.sleep(0.05)
    assert ("fsgw/veh-test/alive", "SampleKind.DELETE") in live
    sess.close()


def test_diagnostics_never_slow_the_cycle():
    """The cycle's diagnostics tap returns at once, with no subscriber and with a subscriber that stalls
    (its callback blocks for seconds): the publishing happens on the diagnostics thread, behind a bounded
    drop-oldest queue. Asserted on the tap's own duration: the cycle's time is dominated by the verifier
    and the frames and varies too much between runs to show a blocked tap on a shared CI host."""
    from gateway.diagnostics import Diagnostics

    from .harness import Loop

    def tapped(diag):
        """Per-call durations of the diagnostics tap [s] over 40 cycles, and the median cycle [s]."""
        lp = Loop(accel=0.5)
        taps = []

        def tap(*a, **k):
            t = time.perf_counter()
            diag.publish(*a, **k)
            taps.append(time.perf_counter() - t)

        lp.gw.diag = tap
        try:
            lp.run(5)
            ts = []
            for _ in range(40):
                t = time.perf_counter()
                lp.gw.step(lp.t)
                ts.append(time.perf_counter() - t)
                lp.sim_bus.recv(0)
                lp.send_inputs()
                lp.t += lp.cfg.period_s
                lp.k += 1
            return taps, float(np.median(ts))
        finally:
            lp.close()

    ep = f"tcp/127.0.0.1:{_free_port()}"
    d1 = Diagnostics("nosub", ZenohConfig(True, (ep,), (), 8))
    d1.start()
    d1.ready.wait(5)
    alone, cycle_alone = tapped(d1)
    stall = threading.Event()
    got = []

    def slow(sample):
        got.append(1)
        stall.wait(5)                                # a subscriber callback that blocks

    import zenoh

    from gateway.diagnostics import zenoh_config
    sess = zenoh.open(zenoh_config(ZenohConfig(True, (), (ep,))))
    sub = sess.declare_subscriber("fsgw/**", slow)
    time.sleep(0.3)
    stalled, cycle_stalled = tapped(d1)
    stall.set()
    d1.stop()
    sess.close()
    del sub
    print(f"diagnostics tap: median {np.median(alone) * 1e6:.0f} us / max {max(alone) * 1e3:.2f} ms alone, "
          f"median {np.median(stalled) * 1e6:.0f} us / max {max(stalled) * 1e3:.2f} ms with a stalled subscriber "
          f"(median cycle {cycle_alone * 1e3:.1f} / {cycle_stalled * 1e3:.1f} ms), dropped {d1.dropped}")
    assert got, "the stalling subscriber received nothing: the test did not test a stall"
    assert len(alone) >= 40 and len(stalled) >= 40
    # a tap that waited for the subscriber would take up to its 5 s stall; 0.1 s leaves room for CI noise
    assert max(alone) < 0.1 and max(stalled) < 0.1
    assert np.median(stalled) < 0.002


def test_a_stop_signal_ends_a_loop_waiting_on_the_stop_event():
    """SIGTERM lands on the main thread between two bytecodes, often inside ``stop.wait()`` with the
    event's lock held: the handler must not set the event there (that deadlocked the service's shutdown).
    A loop that only waits on the event, signalled at random moments, ends every time."""
    import random

    child = ("import threading\nfrom gateway.runtime import stop_on_signals\nstop = threading.Event()\n"
             "stop_on_signals(stop)\nprint('ready', flush=True)\nwhile not stop.is_set():\n    stop.wait(0.0)\n")
    rng = random.Random(7)
    hung = 0
    for _ in range(40):
        p = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True, cwd=ROOT)
        assert p.stdout.readline().strip() == "ready"
        time.sleep(rng.random() * 0.02)
        p.send_signal(signal.SIGTERM)
        try:
            assert p.wait(5) == 0
        except subprocess.TimeoutExpired:
            hung += 1
            p.kill()
            p.wait()
        p.stdout.close()
    assert hung == 0
