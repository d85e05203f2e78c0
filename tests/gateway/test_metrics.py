"""The Prometheus endpoint ([metrics]): what a scrape returns after known events, and its configuration."""

import socket
import threading
import time
import urllib.request

import pytest
from prometheus_client.parser import text_string_to_metric_families

from gateway.config import CanConfig, Config, ConfigError, EndpointConfig, ZenohConfig, parse_config
from gateway.metrics import GatewayMetrics
from tests.gateway.harness import Loop
from tests.gateway.test_gateway import _ego_signals, _frame


def _scrape(port: int) -> dict:
    """{(name, labels as a sorted tuple): value} of one scrape."""
    text = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5).read().decode()
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for fam in text_string_to_metric_families(text) for s in fam.samples}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scrape_counts_cycles_faults_and_rejections():
    lp = Loop()
    metrics = GatewayMetrics(lp.gw)
    metrics.serve("127.0.0.1", 0)
    try:
        n = 0
        for _ in range(60):                    # until NOMINAL, every cycle observed
            lp.cycle()
            metrics.observe()
            n += 1
            if lp.gw.last_record.mode == "NOMINAL":
                break
        assert lp.gw.last_record.mode == "NOMINAL"
        bad = _frame(lp, "EgoState", _ego_signals(lp))
        bad.data[0] ^= 0x5A                    # a CRC error raises E2E_ERROR
        lp.cycle(inject=[bad])
        metrics.observe()
        n += 1
        m = _scrape(metrics.port)
        assert m[("fsgw_cycle_seconds_count", ())] == n
        assert m[("fsgw_cycles_total", ())] == lp.gw.stats.cycles == n
        assert m[("fsgw_verified_total", ())] == lp.gw.stats.verified >= 1
        assert m[("fsgw_deadline_misses_total", ())] == lp.gw.stats.deadline_misses
        assert m[("fsgw_frames_rejected_total", (("reason", "crc"),))] == 1
        assert m[("fsgw_faults_raised_total", (("fault", "E2E_ERROR"),))] == 1
        assert m[("fsgw_fault_active", (("fault", "E2E_ERROR"),))] == 1
        assert m[("fsgw_fault_active", (("fault", "DEADLINE_MISS"),))] == 0
        assert m[("fsgw_mode", (("fsgw_mode", "NOMINAL"),))] == 1
        assert m[("fsgw_budget_seconds", ())] == pytest.approx(lp.cfg.budget_s)
        # the buckets are multiples of the budget: the cycle's own budget is one of them
        assert ("fsgw_cycle_seconds_bucket", (("le", repr(lp.cfg.budget_s)),)) in m
        for _ in range(30):                    # the fault's hold time passes: no longer active, still counted
            lp.cycle()
            metrics.observe()
        m = _scrape(metrics.port)
        assert m[("fsgw_fault_active", (("fault", "E2E_ERROR"),))] == 0
        assert m[("fsgw_faults_raised_total", (("fault", "E2E_ERROR"),))] == 1
    finally:
        metrics.stop()
        lp.close()


def test_service_serves_metrics_and_stops_them():
    from gateway import service

    port = _free_port()
    cfg = Config(zenoh=ZenohConfig(enabled=False), can=CanConfig("virtual", "fsgw-metrics-test"),
                 metrics=EndpointConfig(listen=f"127.0.0.1:{port}"))
    stop = threading.Event()
    th = threading.Thread(target=service.run_service, args=(cfg, stop), daemon=True)
    th.start()
    try:
        m = {}
        for _ in range(100):                   # the map and verifier load first
            try:
                m = _scrape(port)
                if m.get(("fsgw_cycles_total", ()), 0) >= 3:
                    break
            except OSError:
                pass
            time.sleep(0.1)
        assert m.get(("fsgw_cycles_total", ()), 0) >= 3
        # no inputs at all: the stale-input faults are raised and the command is STANDSTILL
        assert m[("fsgw_fault_active", (("fault", "EGO_STALE"),))] == 1
        assert m[("fsgw_mode", (("fsgw_mode", "STANDSTILL"),))] == 1
    finally:
        stop.set()
        th.join(10)
    assert not th.is_alive()
    with pytest.raises(OSError):               # the endpoint went with the service
        _scrape(port)


def test_service_reports_a_port_in_use():
    from gateway import service

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        cfg = Config(zenoh=ZenohConfig(enabled=False), can=CanConfig("virtual", "fsgw-metrics-busy"),
                     metrics=EndpointConfig(listen=f"127.0.0.1:{busy.getsockname()[1]}"))
        with pytest.raises(ConfigError, match="metrics.listen: cannot listen"):
            service.run_service(cfg, threading.Event())


@pytest.mark.parametrize("doc, error", [
    ({"listen": "192.0.2.1:9108"}, "not a loopback address"),
    ({"listen": "9108"}, "not host:port"),
    ({"listen": "127.0.0.1:99999"}, "not host:port"),
    ({"listen": "127.0.0.1:9108", "port": 1}, "unknown key"),
])
def test_metrics_config_errors(doc, error):
    with pytest.raises(ConfigError, match=error):
        parse_config({"metrics": doc})


def test_metrics_config_off_by_default_and_remote_on_request():
    assert parse_config({}).metrics.listen == ""
    cfg = parse_config({"metrics": {"listen": "0.0.0.0:9108", "allow_remote": True}}).metrics
    assert cfg.host_port == ("0.0.0.0", 9108)
    assert parse_config({"metrics": {"listen": "[::1]:9108"}}).metrics.host_port == ("::1", 9108)
