"""The same scenario with the gateway as its own process: udp_multicast inside a network namespace the
tool creates (never on the host network)."""

import math
import os
import subprocess

from hil_sim.scenario import load_scenario
from hil_sim.transports import run_external


def test_udp_multicast_in_a_network_namespace():
    assert os.geteuid() == 0, "this test creates a network namespace: it needs root (CI runs as root)"
    before = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    sc = load_scenario("static-obstacle")
    r = run_external(sc, "udp_multicast")
    assert not r.collision and r.assumptions_kept
    front = r.final["x"] + math.cos(r.final["yaw"]) * (4.5 - 0.75)
    assert r.final["v"] < 0.05 and front < 58.0            # stopped in front of the obstacle, as in-process
    assert r.interventions >= 1
    after = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert after == before                                  # the namespace was removed


def test_started_file_read_while_being_written(tmp_path):
    """The restart test's reader polls for the simulator's ``started`` file; one seen between its creation
    and its content (CI once read '') must not crash the harness (the writer now renames it into place)."""
    import time

    from hil_sim.transports import _started_at

    f = tmp_path / "started"
    f.write_text("")
    assert abs(_started_at(f) - time.monotonic()) < 1.0
    f.write_text(repr(123.5))
    assert _started_at(f) == 123.5
    assert abs(_started_at(tmp_path / "missing") - time.monotonic()) < 1.0
