"""``fsgw replay --ray``: 20 recorded lock-step runs replayed on a local Ray cluster of 2 workers (a head
node started by the test), one worker killed on the way; the fleet report equals the serial run's. Ray
runs from a venv layered over this one (its own site-packages first: Ray needs a newer protobuf than the
one commonroad-io pins here), as ``pip install 'fsgw[fleet]'`` would give a user."""

from __future__ import annotations

import dataclasses
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import sysconfig
import threading
import time
from pathlib import Path

import pytest

from gateway.cli import main
from hil_sim.recording_log import run_recorded
from hil_sim.scenario import family

ROOT = Path(__file__).resolve().parents[2]
LOGS = 20
TIMING = {"cycle_ms_median"}              # wall-clock: the only fields allowed to differ between runs


@pytest.fixture(scope="module")
def fleet_python(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fleet-venv")
    subprocess.run([sys.executable, "-m", "venv", str(d)], check=True)
    py = d / "bin" / "python"
    spec = next(s for s in _fleet_extra() if s.startswith("ray"))
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", spec], check=True)
    site = subprocess.check_output([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                   text=True).strip()
    base = sysconfig.get_paths()["purelib"]          # this venv's packages (fsgw among them), after Ray's own
    Path(site, "zz-fsgw-base.pth").write_text(f"import site; site.addsitedir({base!r})\n")
    return py


def _fleet_extra() -> list[str]:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["fleet"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """20 seeds of the random-malicious family, 2 s each, recorded with their replay configurations."""
    d = tmp_path_factory.mktemp("fleet-logs")
    for seed in range(LOGS):
        run_recorded(dataclasses.replace(family("random-malicious", seed), duration=2.0), d / f"drive-{seed:02d}.blf")
    return d


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill_one_task_worker(stop: threading.Event, killed: list) -> None:
    """SIGKILL the first worker process seen running a replay task (Ray names it ray::replay_row)."""
    while not stop.is_set() and not killed:
        for pid in os.listdir("/proc"):
            try:
                cmd = Path("/proc", pid, "cmdline").read_bytes()
            except OSError:
                continue
            if pid.isdigit() and b"ray::replay_row" in cmd:
                os.kill(int(pid), signal.SIGKILL)
                killed.append(int(pid))
                return
        time.sleep(0.05)


def test_fleet_replay_on_ray_equals_the_serial_run(fleet_python, logs, tmp_path):
    serial = tmp_path / "serial.json"
    assert main(["replay", str(logs), "--json", str(serial), "--quiet"]) in (0, 1)
    ray_bin = fleet_python.parent / "ray"
    port = _free_port()
    token = tmp_path / "ray-token"                           # Ray's token authentication, as on a real cluster
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", PYTHONPATH=str(ROOT), RAY_AUTH_TOKEN_PATH=str(token))
    start = subprocess.run([str(ray_bin), "start", "--head", "--num-cpus", "2", "--port", str(port),
                            "--node-ip-address", "127.0.0.1", "--include-dashboard=false", "--disable-usage-stats"],
                           env=env, capture_output=True, text=True)
    assert start.returncode == 0, start.stdout[-2000:] + start.stderr[-2000:]
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_one_task_worker, args=(stop, killed), daemon=True)
    killer.start()
    try:
        out = tmp_path / "ray.json"
        run = subprocess.run([str(fleet_python), "-m", "gateway.cli", "replay", "--ray", f"127.0.0.1:{port}", str(logs),
                              "--json", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    finally:
        stop.set()
        subprocess.run([str(ray_bin), "stop", "--force"], env=env, capture_output=True)
    assert run.returncode in (0, 1), run.stderr[-3000:]
    assert killed, "no replay task was seen running, so none was killed"
    assert "fleet replay" in run.stderr                       # the progress bar
    a, b = json.loads(serial.read_text()), json.loads(out.read_text())
    assert len(a["logs"]) == len(b["logs"]) == LOGS and not b["fleet"]["errors"]
    for x, y in zip(a["logs"], b["logs"]):
        assert {k: v for k, v in x.items() if k not in TIMING} == {k: v for k, v in y.items() if k not in TIMING}
    assert a["fleet"] == b["fleet"]
    fleet = b["fleet"]
    assert fleet["logs"] == LOGS and fleet["interventions"] > 0 and fleet["cycles"] > 20 * 30
    assert fleet["interventions_per_hour"] == pytest.approx(fleet["interventions"] / fleet["hours"])
    assert fleet["interventions_per_100km"] == pytest.approx(100 * fleet["interventions"] / fleet["km"])
    assert sum(fleet["reasons"].values()) == fleet["interventions"]
    assert all(Path(s["log"]).exists() for s in fleet["worst_scenes"])       # linked to their logs


def test_a_bad_log_is_a_row_with_its_error(tmp_path):
    from gateway.fleet import fleet_report, replay_row

    bad = tmp_path / "broken.blf"
    bad.write_bytes(b"not a log")
    row = replay_row(str(bad), None)
    assert "cannot read the log" in row["error"]
    rep = fleet_report([row])
    assert rep["logs_failed"] == 1 and rep["errors"] == {str(bad): row["error"]}
    assert main(["replay", str(tmp_path), "--quiet"]) == 2
