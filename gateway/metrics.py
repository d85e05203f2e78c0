"""Prometheus metrics of a running gateway, for fleet monitoring (``[metrics] listen``, off by default,
loopback unless ``allow_remote``; the optional extra ``fsgw[metrics]`` installs prometheus-client).

Exported: ``fsgw_cycle_seconds`` (histogram of the cycle's compute time, buckets around the budget),
``fsgw_budget_seconds``, the gateway's counters (``fsgw_cycles_total``, ``fsgw_verifications_total``,
``fsgw_verified_total``, ``fsgw_deadline_misses_total``, ``fsgw_budget_exhausted_total``,
``fsgw_interventions_total``, ``fsgw_cycle_errors_total``, ``fsgw_frames_total``,
``fsgw_frames_rejected_total{reason}``), per fault ``fsgw_faults_raised_total{fault}`` (cycles in which it
was newly raised) and ``fsgw_fault_active{fault}``, and the commanded mode ``fsgw_mode{fsgw_mode}``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

from .command import Mode
from .faults import Fault

log = logging.getLogger("fsgw.metrics")

# the cycle-time buckets as multiples of the budget: a miss and its size stay visible on any budget
BUDGET_MULTIPLES = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0)

# the Stats fields exported as counters: name suffix -> (attribute, help)
COUNTERS = {"cycles": ("cycles", "control cycles run"),
            "verifications": ("verifications", "verifications started"),
            "verified": ("verified", "verifications that found a fail-safe trajectory"),
            "deadline_misses": ("deadline_misses", "verifications that missed the cycle's deadline"),
            "budget_exhausted": ("budget_exhausted", "verifications that ran out of their compute budget"),
            "interventions": ("interventions", "changes from NOMINAL to a fail-safe or standstill command"),
            "cycle_errors": ("cycle_errors", "cycles that raised and were skipped"),
            "frames": ("frames", "CAN frames received")}


class GatewayMetrics:
    """The metrics of one gateway: ``observe()`` after every cycle, ``serve()`` starts the HTTP endpoint."""

    def __init__(self, gateway) -> None:
        from prometheus_client import CollectorRegistry, Enum, Gauge, Histogram

        self.gw = gateway
        self.registry = CollectorRegistry()
        budget = gateway.cfg.budget_s
        self.cycle = Histogram("fsgw_cycle_seconds", "compute time of a control cycle", registry=self.registry,
                               buckets=[round(m * budget, 6) for m in BUDGET_MULTIPLES])
        Gauge("fsgw_budget_seconds", "the verification's compute budget per cycle",
              registry=self.registry).set(budget)
        self.active = Gauge("fsgw_fault_active", "the fault is raised now", ["fault"], registry=self.registry)
        self.mode = Enum("fsgw_mode", "the commanded mode", states=[m.name for m in Mode], registry=self.registry)
        self.raised: dict[str, int] = {f.name: 0 for f in Fault}
        for name in self.raised:
            self.active.labels(fault=name).set(0)
        self._held: set[str] = set()
        self.registry.register(_StatsCollector(self))
        self.server = None

    def observe(self) -> None:
        """Account the gateway's last cycle record."""
        rec = self.gw.last_record
        if rec is None:
            return
        self.cycle.observe(rec.cycle_ms / 1e3)
        self.mode.state(rec.mode)
        now = set(rec.faults)
        for name in now - self._held:
            self.raised[name] = self.raised.get(name, 0) + 1
        for name in now ^ self._held:
            self.active.labels(fault=name).set(1 if name in now else 0)
        self._held = now

    def serve(self, host: str, port: int) -> None:
        from prometheus_client import start_http_server

        self.server, _ = start_http_server(port, addr=host, registry=self.registry)
        log.info("Prometheus metrics on http://%s:%d/metrics", host, self.server.server_port)

    @property
    def port(self) -> int:
        return self.server.server_port

    def stop(self) -> None:
        if self.server is not None:
            self.server.shutdown()
            self.server.server_close()
            self.server = None


class _StatsCollector:
    """The gateway's counters, read when scraped (they are the gateway's own, not copies)."""

    def __init__(self, metrics: GatewayMetrics) -> None:
        self.metrics = metrics

    def collect(self) -> Iterator:
        from prometheus_client.core import CounterMetricFamily

        st = self.metrics.gw.stats
        for suffix, (attr, doc) in COUNTERS.items():
            yield CounterMetricFamily(f"fsgw_{suffix}", doc, value=getattr(st, attr))
        rejected = CounterMetricFamily("fsgw_frames_rejected", "frames rejected by a receive check", labels=["reason"])
        for reason, n in sorted(dict(st.rejected).items()):
            rejected.add_metric([str(reason)], n)
        yield rejected
        raised = CounterMetricFamily("fsgw_faults_raised", "cycles in which the fault was newly raised",
                                     labels=["fault"])
        for name, n in self.metrics.raised.items():
            raised.add_metric([name], n)
        yield raised
