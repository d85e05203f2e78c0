"""The configuration of a gateway that talks to the simulator: the scenario's map, SecOC under the
simulation's keys (the simulator signs with them), no Zenoh; the bus and budget mode as the run needs."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from gateway.config import BudgetMode
from gateway.secoc import Keys, write_keys
from verifier import MapRef

UNIT_CONFIG = Path(__file__).resolve().parent.parent / "systemd" / "fsgw.toml"


def unit_tracking_margins() -> tuple[float, float]:
    """(along, across) tracking margins of the unit's configuration: the simulated vehicle's error when it
    runs in real time beside a gateway process (commands late by the schedulers of two processes)."""
    pred = tomllib.loads(UNIT_CONFIG.read_text())["verifier"]["prediction"]
    return float(pred["tracking_margin_lon"]), float(pred["tracking_margin_lat"])


def write_gateway_config(path: Path, map_ref: MapRef, keys: Path, can: tuple[str, str] | None = None,
                         budget_mode: BudgetMode | None = None,
                         tracking: tuple[float, float] | None = None) -> Path:
    """``path`` (TOML, mode 0644) and the simulation's key file ``keys`` beside it; ``can``: (interface,
    channel) of an external gateway's bus; ``tracking``: (along, across) tracking margins, the verifier's
    defaults (exact tracking) if None."""
    keys.unlink(missing_ok=True)                      # ours: the simulation's keys, written afresh
    write_keys(keys, Keys.for_simulation())
    lines = ['vehicle_id = "hil"']
    if can is not None:
        lines += ["[can]", f'interface = "{can[0]}"', f'channel = "{can[1]}"', "fd = true"]
    lines += ["[map]", f'path = "{map_ref}"']
    if budget_mode is not None:
        lines += ["[cycle]", f'budget_mode = "{budget_mode.value}"']
    if tracking is not None:
        lines += ["[verifier.prediction]", f"tracking_margin_lon = {tracking[0]!r}",
                  f"tracking_margin_lat = {tracking[1]!r}"]
    lines += ["[zenoh]", "enabled = false", "[secoc]", "enabled = true", f'key_file = "{keys.resolve()}"']
    path.write_text("\n".join(lines) + "\n")
    os.chmod(path, 0o644)
    return path
