"""A lock-step run recorded as the gateway saw it: its CAN log (gateway/record.py, stamped with the
simulated time) and, beside it, the gateway configuration that replays it (``fsgw replay LOG --config``):
the scenario's map, the simulation's SecOC keys, the modelled budget."""

from __future__ import annotations

from pathlib import Path

from gateway.config import BudgetMode
from gateway.record import RecordingBus, RotatingRecorder

from .gateway_config import write_gateway_config

from .runner import RunResult, run_scenario
from .scenario import Scenario


def replay_config(sc: Scenario, log: Path) -> Path:
    """``LOG.toml`` (and ``LOG.keys``) beside the log: the live run's gateway configuration."""
    return write_gateway_config(log.with_suffix(".toml"), sc.map_ref, log.with_suffix(".keys"),
                                budget_mode=BudgetMode.MODELLED)


def run_recorded(sc: Scenario, log: str | Path, **kw) -> tuple[RunResult, Path]:
    """Run ``sc`` in lock-step with the gateway's CAN traffic recorded to ``log``; the result and the
    replay configuration's path."""
    log = Path(log)
    rec = RotatingRecorder(log)
    try:
        r = run_scenario(sc, wrap_gateway_bus=lambda bus, clock: RecordingBus(bus, rec, clock), **kw)
    finally:
        rec.stop()
    return r, replay_config(sc, log)
