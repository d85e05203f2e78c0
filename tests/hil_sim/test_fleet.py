"""``fsgw replay --ray``: 20 recorded lock-step runs replayed on a local Ray cluster of 2 workers (a head
node started by the test), one worker killed on the way; the fleet report equals the serial run's; the same
for ``hil-sim batch --ray`` and the seeds of a family. Ray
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
BATCH_SEEDS = 6
BATCH_TIMING = {"cycle_ms_median", "cycle_ms_p99"}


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


def _kill_one_task_worker(stop: threading.Event, killed: list, task: bytes) -> None:
    """SIGKILL the first worker process seen running ``task`` (Ray names the process ray::<function>)."""
    while not stop.is_set() and not killed:
        for pid in os.listdir("/proc"):
            try:
                cmd = Path("/proc", pid, "cmdline").read_bytes()
            except OSError:
                continue
            if pid.isdigit() and b"ray::" + task in cmd:
                os.kill(int(pid), signal.SIGKILL)
                killed.append(int(pid))
                return
        time.sleep(0.05)


@pytest.fixture(scope="module")
def ray_cluster(fleet_python, tmp_path_factory):
    """A Ray head node with 2 CPUs and token authentication, as on a real cluster: (its address, the env)."""
    ray_bin = fleet_python.parent / "ray"
    port = _free_port()
    token = tmp_path_factory.mktemp("ray") / "ray-token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", PYTHONPATH=str(ROOT), RAY_AUTH_TOKEN_PATH=str(token))
    start = subprocess.run([str(ray_bin), "start", "--head", "--num-cpus", "2", "--port", str(port),
                            "--node-ip-address", "127.0.0.1", "--include-dashboard=false", "--disable-usage-stats"],
                           env=env, capture_output=True, text=True)
    assert start.returncode == 0, start.stdout[-2000:] + start.stderr[-2000:]
    try:
        yield f"127.0.0.1:{port}", env
    finally:
        subprocess.run([str(ray_bin), "stop", "--force"], env=env, capture_output=True)


def _run_killing_one_worker(cmd: list[str], env: dict, task: bytes) -> subprocess.CompletedProcess:
    """``cmd`` run while one worker running ``task`` is SIGKILLed (its task retried)."""
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_one_task_worker, args=(stop, killed, task), daemon=True)
    killer.start()
    try:
        run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    finally:
        stop.set()
    assert killed, f"no {task.decode()} task was seen running, so none was killed"
    return run


def test_fleet_replay_on_ray_equals_the_serial_run(fleet_python, ray_cluster, logs, tmp_path):
    address, env = ray_cluster
    serial = tmp_path / "serial.json"
    assert main(["replay", str(logs), "--json", str(serial), "--quiet"]) in (0, 1)
    out = tmp_path / "ray.json"
    run = _run_killing_one_worker([str(fleet_python), "-m", "gateway.cli", "replay", "--ray", address, str(logs),
                                   "--json", str(out)], env, b"replay_row")
    assert run.returncode in (0, 1), run.stderr[-3000:]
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


def test_batch_on_ray_equals_the_serial_run(fleet_python, ray_cluster, tmp_path):
    """``hil-sim batch --ray``: the seeds' results (all but wall-clock times) equal a serial batch's."""
    from hil_sim.cli import run_batch

    address, env = ray_cluster
    serial = run_batch("random-malicious", range(BATCH_SEEDS), jobs=1, progress=False, duration=3.0)
    out = tmp_path / "batch.json"
    run = _run_killing_one_worker([str(fleet_python), "-m", "hil_sim.cli", "batch", "random-malicious", "--seeds",
                                   str(BATCH_SEEDS), "--duration", "3", "--ray", address, "--json", str(out)],
                                  env, b"run_seed")
    assert run.returncode == 0, run.stderr[-3000:]
    assert "batch random-malicious" in run.stderr             # the progress bar
    got = json.loads(out.read_text())
    want = [json.loads(json.dumps(r.row(), default=str)) for r in serial]
    assert [_untimed(r) for r in got["results"]] == [_untimed(r) for r in want]
    assert got["runs"] == BATCH_SEEDS and got["collisions"] == sum(r.collision for r in serial)
    assert sum(r["interventions"] for r in want) > 0          # the seeds exercise the gateway


def _untimed(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in BATCH_TIMING}


def test_a_bad_log_is_a_row_with_its_error(tmp_path):
    from gateway.fleet import fleet_report, replay_row

    bad = tmp_path / "broken.blf"
    bad.write_bytes(b"not a log")
    row = replay_row(str(bad), None)
    assert "cannot read the log" in row["error"]
    rep = fleet_report([row])
    assert rep["logs_failed"] == 1 and rep["errors"] == {str(bad): row["error"]}
    assert main(["replay", str(tmp_path), "--quiet"]) == 2
