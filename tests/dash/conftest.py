"""Processes for the dashboard tests: HIL simulator runs whose gateway publishes over Zenoh, `fsgw dash`,
and a real headless Chromium (Debian's, installed by scripts/browser_setup.sh) driven by Playwright."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("FSGW_ARTIFACTS", ROOT / "artifacts"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 60.0, proc: subprocess.Popen | None = None) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process exited with {proc.returncode} before listening on {port}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listening on 127.0.0.1:{port} after {timeout} s")


class Procs:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, name: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen([sys.executable, *args], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"))
        p.log_path = self.tmp / f"{name}.log"
        self.procs.append(p)
        return p

    def gateway_sim(self, scenario: str, vid: str, port: int, repeat: int = 1) -> subprocess.Popen:
        p = self.start("-m", "hil_sim.cli", "run", scenario, "--realtime", "--zenoh", f"tcp/127.0.0.1:{port}",
                       "--vehicle-id", vid, "--repeat", str(repeat), name=f"sim-{vid}")
        wait_port(port, proc=p)
        return p

    def dash(self, *zenoh_ports: int, extra: tuple[str, ...] = ()) -> str:
        http = free_port()
        args = ["-m", "gateway.cli", "dash", "--listen", f"127.0.0.1:{http}"]
        for zp in zenoh_ports:
            args += ["--connect", f"tcp/127.0.0.1:{zp}"]
        p = self.start(*args, *extra, name=f"dash-{http}")
        wait_port(http, proc=p)
        return f"http://127.0.0.1:{http}/"

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.close()


@pytest.fixture(scope="session")
def browser():
    """Debian's Chromium, headless, through Playwright (installs Chromium if the machine lacks it)."""
    if not Path("/usr/bin/chromium").exists():
        subprocess.run(["bash", str(ROOT / "scripts" / "browser_setup.sh")], check=True)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                               args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                                     "--disable-background-networking", "--disable-component-update",
                                     "--disable-sync"])
        yield b
        b.close()


def fetch_json(url: str):
    import json

    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())
