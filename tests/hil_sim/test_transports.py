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


def test_a_gateway_process_is_configured_with_the_units_tracking_margins(tmp_path):
    """Across processes in real time the vehicle does not track exactly: the external gateway's config
    carries the unit's tracking margins (systemd/fsgw.toml), which the gateway reads."""
    import tomllib

    from gateway.config import parse_config
    from hil_sim.gateway_config import UNIT_CONFIG, unit_tracking_margins, write_gateway_config

    unit = tomllib.loads(UNIT_CONFIG.read_text())["verifier"]["prediction"]
    margins = unit_tracking_margins()
    assert margins == (unit["tracking_margin_lon"], unit["tracking_margin_lat"]) and min(margins) > 0
    cfg = write_gateway_config(tmp_path / "gw.toml", load_scenario("static-obstacle").map_ref, tmp_path / "k",
                               tracking=margins)
    pred = parse_config(tomllib.loads(cfg.read_text()), tmp_path).params.prediction
    assert (pred.tracking_margin_lon, pred.tracking_margin_lat) == margins
