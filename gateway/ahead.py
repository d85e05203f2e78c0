"""Routes built ahead of the cycles that need them: at start-up for at most ``STARTUP_S``, then between
cycles, in the idle part of the period, the routes near the ego (``Verifier.prebuild``). A route built
inside a cycle costs that cycle's verification 10-300 ms of its budget; built ahead it costs none. Verdicts
do not depend on it: a route is the same whenever it is built."""

from __future__ import annotations

import logging
import time

from verifier import Verifier

from .worker import DeadlineBudget

log = logging.getLogger("fsgw")

STARTUP_S = 1.0     # start-up builds routes for at most this long (all of them on a map of a few roads)
IDLE_SHARE = 0.6    # between cycles, build until this share of the period after the cycle's start


def prepare(verifier: Verifier) -> int:
    """The map-wide tables and, for up to STARTUP_S, routes; the number of routes built."""
    return verifier.prepare(budget=DeadlineBudget(time.perf_counter() + STARTUP_S))


class RoutesAhead:
    """Builds the routes near the ego between cycles, within the idle part of the period."""

    def __init__(self, verifier: Verifier, period_s: float) -> None:
        self.verifier = verifier
        self.period_s = period_s
        self.built = 0

    def after_cycle(self, cycle_start: float, ego: tuple[float, float, float, float] | None) -> int:
        """``cycle_start``: the cycle's time.perf_counter(); ``ego``: (x, y, yaw, v) or None. Never raises."""
        if ego is None:
            return 0
        budget = DeadlineBudget(cycle_start + IDLE_SHARE * self.period_s)
        try:
            n = self.verifier.prebuild(float(ego[0]), float(ego[1]), float(ego[2]), budget)
        except Exception as exc:  # noqa: BLE001 - a route that cannot be built fails its cycle, not the loop
            log.warning("building the routes near the ego failed: %r", exc)
            return 0
        self.built += n
        return n
