"""Fleet-scale replay: many recorded logs replayed, serially or on a Ray cluster (``fsgw replay --ray
[ADDRESS] DIR...``; the optional extra ``fsgw[fleet]``), into one fleet report: a row per log and the fleet's
totals (hours, km, interventions per hour and per 100 km, the reasons, the worst scenes with their log and
time).

On Ray every log is one task (a local cluster when no address is given); a task whose worker dies is
retried (``MAX_RETRIES``), a log that cannot be read is a row with its error, not a failed run. Each task
replays in lock-step with the modelled budget, so the rows equal the serial run's.
"""

from __future__ import annotations

import math
import re
import sys
from collections import Counter
from pathlib import Path
from typing import Callable

LOG_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".mf4")
MAX_RETRIES = 3          # a task whose worker process died is run again this often
WORST = 10               # scenes listed in the fleet report


def expand_logs(paths: list[str]) -> list[str]:
    """The logs named, a directory standing for every log under it (sorted)."""
    out: list[str] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(str(f) for f in p.rglob("*") if f.suffix.lower() in LOG_SUFFIXES and f.is_file())
        else:
            out.append(str(p))
    return out


def config_for(log: str, config: str | None):
    """The configuration a log replays with: ``config`` if given, else LOG.toml beside the log if there is one
    (``hil-sim run --record`` writes it), else the defaults."""
    from .config import Config, ZenohConfig
    from .resources import load_config

    beside = Path(log).with_suffix(".toml")
    path = config or (str(beside) if beside.is_file() else None)
    return load_config(path) if path else Config(zenoh=ZenohConfig(enabled=False))


def replay_row(log: str, config: str | None) -> dict:
    """One log's report as a dict (its error instead, if it cannot be replayed)."""
    from .config import ConfigError
    from .replay import ReplayError, replay

    try:
        return replay(log, config_for(log, config)).as_dict()
    except (ConfigError, ReplayError, OSError) as exc:
        return {"log": log, "error": str(exc)}


def replay_serial(logs: list[str], config: str | None) -> list[dict]:
    return [replay_row(log, config) for log in logs]


def replay_on_ray(logs: list[str], config: str | None, address: str | None = None, progress: bool = True) -> list[dict]:
    """Every log as a Ray task on the cluster at ``address`` (a new local one if None), with a progress bar;
    the rows in the order of ``logs``."""
    return map_on_ray(replay_row, [(log, config) for log in logs], address, progress, "fleet replay", " logs")


def map_on_ray(fn: Callable, calls: list[tuple], address: str | None = None, progress: bool = True,
               desc: str = "ray", unit: str = " tasks") -> list:
    """``fn(*args)`` for each of ``calls`` as a Ray task (retried if its worker dies) on the cluster at
    ``address`` (a new local one if None), with a progress bar; the results in the order of ``calls``."""
    import ray
    from tqdm import tqdm

    started = not ray.is_initialized()
    if started:
        ray.init(address=address or None, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
    try:
        task = ray.remote(max_retries=MAX_RETRIES)(fn)
        refs = [task.remote(*args) for args in calls]
        pending = list(refs)
        with tqdm(total=len(refs), desc=desc, unit=unit, disable=not progress, file=sys.stderr) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                bar.update(len(done))
        return ray.get(refs)
    finally:
        if started:
            ray.shutdown()


def reason_kind(reason: str) -> str:
    """A reason without its numbers (to count reasons over a fleet)."""
    return re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", reason)[:160]


def _left(ttr: float) -> float:
    return -1.0 if ttr is None or math.isnan(ttr) else ttr


def fleet_report(rows: list[dict]) -> dict:
    """The fleet's totals over the rows, the reasons of the interventions and the worst scenes."""
    ok = [r for r in rows if "error" not in r]
    hours = sum(r["duration_s"] for r in ok) / 3600.0
    km = sum(r["distance_m"] for r in ok) / 1000.0
    interventions = [(r["log"], iv) for r in ok for iv in r["interventions"]]
    # the worst scenes: interventions with the least time-to-react left (NaN: none was in execution)
    worst = sorted(interventions, key=lambda x: _left(x[1]["time_to_react"]))[:WORST]
    return {"logs": len(rows), "logs_failed": len(rows) - len(ok), "cycles": sum(r["cycles"] for r in ok),
            "hours": hours, "km": km, "interventions": len(interventions),
            "interventions_per_hour": len(interventions) / hours if hours else None,
            "interventions_per_100km": 100.0 * len(interventions) / km if km else None,
            "verified_share": (sum(r["verified"] for r in ok) / sum(r["verifications"] for r in ok)
                               if sum(r["verifications"] for r in ok) else None),
            "logs_differing_from_recorded": sum(1 for r in ok if r["commands_differing"]),
            "reasons": dict(Counter(reason_kind(iv["reason"]) for _, iv in interventions).most_common()),
            "worst_scenes": [{"log": log, "t": iv["t"], "time_to_react": iv["time_to_react"], "reason": iv["reason"]}
                             for log, iv in worst],
            "errors": {r["log"]: r["error"] for r in rows if "error" in r}}
