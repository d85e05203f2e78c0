"""A lock-step run recorded as the gateway saw it: its CAN log (gateway/record.py, stamped with the
simulated time) and, beside it, the gateway configuration that replays it (``fsgw replay LOG --config``):
the scenario's map, the simulation's SecOC keys, the modelled budget."""

from __future__ import annotations

import os
from pathlib import Path

from gateway.record import RecordingBus, RotatingRecorder
from gateway.secoc import Keys, write_keys

from .runner import RunResult, run_scenario
from .scenario import Scenario


def replay_config(sc: Scenario, log: Path) -> Path:
    """``LOG.toml`` (and ``LOG.keys``) beside the log: the live run's gateway configuration."""
    keys = log.with_suffix(".keys")
    write_keys(keys, Keys.for_simulation())
    cfg = log.with_suffix(".toml")
    map_path = sc.map if sc.map.endswith(".json") else f"sample:{sc.map}"
    cfg.write_text(f'vehicle_id = "hil"\n[map]\npath = "{map_path}"\n[cycle]\nbudget_mode = "modelled"\n'
                   f'[zenoh]\nenabled = false\n[secoc]\nenabled = true\nkey_file = "{keys.resolve()}"\n')
    os.chmod(cfg, 0o644)
    return cfg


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
