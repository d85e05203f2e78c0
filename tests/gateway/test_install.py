"""The package installs as the README says: a wheel built from the tree, installed into a fresh venv
outside it, carries the DBC, the sample maps and the dashboard's assets; `fsgw check-config` accepts the
unit's example config, and the unit's ExecStart command starts the service (READY=1) on a virtual bus."""

import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    wheels = base / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(wheels)],
                   check=True, capture_output=True, timeout=600)
    env = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, timeout=120)
    wheel = next(wheels.glob("fsgw-*.whl"))
    r = subprocess.run([str(env / "bin" / "pip"), "install", "-q", "--disable-pip-version-check", str(wheel)],
                       capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    return env


def run_outside(venv, *args, **kw):
    return subprocess.run([str(venv / "bin" / args[0]), *args[1:]], cwd=venv.parent, capture_output=True,
                          text=True, timeout=120, **kw)


def test_the_installed_package_is_not_the_source_tree(venv):
    r = run_outside(venv, "python", "-c", "import gateway, verifier; print(gateway.__file__, verifier.__file__)")
    assert r.returncode == 0, r.stderr
    assert str(ROOT) not in r.stdout and str(venv) in r.stdout


def test_dbc_maps_and_assets_are_package_data(venv):
    code = ("from gateway.codec import Codec; from verifier import load_road_map, sample_map_path;"
            "from gateway.dash.server import _asset;"
            "print(len(Codec().by_id), len(load_road_map(sample_map_path('curved_3lane')).lanes),"
            " len(_asset('index.html')))")
    r = run_outside(venv, "python", "-c", code)
    assert r.returncode == 0, r.stderr
    messages, lanes, html = map(int, r.stdout.split())
    assert messages >= 9 and lanes == 3 and html > 100


def _example_config(venv, tmp_path, text: str | None = None) -> Path:
    """The unit's example config with its key file made by `fsgw keygen`, as the README installs it."""
    keys = tmp_path / "secoc.keys"
    r = run_outside(venv, "fsgw", "keygen", str(keys))
    assert r.returncode == 0 and oct(keys.stat().st_mode & 0o777) == "0o600", r.stderr
    assert run_outside(venv, "fsgw", "keygen", str(keys)).returncode == 2        # never overwrites
    cfg = tmp_path / "fsgw.toml"
    text = text or (ROOT / "systemd" / "fsgw.toml").read_text()
    assert 'key_file = "/etc/fsgw/secoc.keys"' in text
    cfg.write_text(text.replace('key_file = "/etc/fsgw/secoc.keys"', f'key_file = "{keys}"'))
    return cfg


def test_check_config_accepts_the_units_example_config(venv, tmp_path):
    r = run_outside(venv, "fsgw", "check-config", str(_example_config(venv, tmp_path)))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "OK" in r.stdout and "secoc on" in r.stdout


def test_the_units_execstart_starts_the_service(venv, tmp_path):
    text = (ROOT / "systemd" / "fsgw.toml").read_text()
    text = text.replace('interface = "socketcan"', 'interface = "virtual"').replace('channel = "can0"',
                                                                                   'channel = "fsgw-install"')
    text = text.replace('enabled = true', 'enabled = false', 1)
    text = text.replace('scene_dir = "/var/lib/fsgw/scenes"', f'scene_dir = "{tmp_path / "scenes"}"')
    cfg = _example_config(venv, tmp_path, text)
    exec_start = next(line.split("=", 1)[1] for line in (ROOT / "systemd" / "fsgw.service").read_text().splitlines()
                      if line.startswith("ExecStart="))
    argv = [a.replace("/opt/fsgw", str(venv)).replace("/etc/fsgw/fsgw.toml", str(cfg))
            for a in shlex.split(exec_start)]
    sock_path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    log = tmp_path / "service.log"             # a file, not a pipe nobody drains while it runs
    with open(log, "wb") as out:
        p = subprocess.Popen(argv, cwd=tmp_path, env=dict(os.environ, NOTIFY_SOCKET=sock_path), stdout=out,
                             stderr=subprocess.STDOUT)
    try:
        msgs, end = [], time.monotonic() + 60
        while time.monotonic() < end and not any("READY=1" in m for m in msgs) and p.poll() is None:
            try:
                msgs.append(sock.recv(4096).decode())
            except socket.timeout:
                pass
        assert any("READY=1" in m for m in msgs), log.read_text() if p.poll() is not None else msgs
        time.sleep(2.0)
        assert p.poll() is None, log.read_text()                   # still running
        p.send_signal(signal.SIGTERM)
        assert p.wait(10) == 0, log.read_text()
    finally:
        if p.poll() is None:
            p.kill()
