"""The gateway's routes built ahead: at start-up within its time, between cycles near the ego within the
idle part of the period, never raising."""

from __future__ import annotations

import time

from gateway import ahead
from verifier import Verifier
from verifier.budget import ModelledBudget
from tests.scenes import grid_town


def _ego(m, lane_id: str) -> tuple[float, float, float, float]:
    f = m.lanes[lane_id].frame
    x, y = f.to_cartesian(20.0, 0.0)
    return float(x), float(y), float(f.heading_at(20.0)), 10.0


def test_start_up_builds_routes_while_its_time_lasts(monkeypatch):
    m = grid_town(4)
    monkeypatch.setattr(ahead, "STARTUP_S", 0.0)
    none = Verifier(m)
    assert ahead.prepare(none) == 0 and len(none.routes) == 0
    monkeypatch.setattr(ahead, "STARTUP_S", 600.0)
    every = Verifier(m)
    assert ahead.prepare(every) == len(m.lanes)          # a small map: every route (one chain per lane here)


def test_between_cycles_the_routes_near_the_ego_are_built_within_the_idle_time():
    m = grid_town(5)
    v = Verifier(m)
    v.prepare(budget=ModelledBudget(0.0))
    a = ahead.RoutesAhead(v, period_s=0.1)
    assert a.after_cycle(time.perf_counter() - 1.0, _ego(m, "h1_0_e")) == 0      # the period is over
    assert a.after_cycle(time.perf_counter(), None) == 0                         # no ego state
    built = sum(a.after_cycle(time.perf_counter(), _ego(m, "h1_0_e")) for _ in range(50))
    assert built >= 2 and a.built == built
    assert v.routes.built(m.chains_from("h1_0_e", v.routes.length)[0])


def test_a_route_that_cannot_be_built_does_not_end_the_loop(caplog):
    m = grid_town(4)
    v = Verifier(m)

    def broken(*args, **kwargs):
        raise ValueError("a degenerate chain")

    v.prebuild = broken
    assert ahead.RoutesAhead(v, 0.1).after_cycle(time.perf_counter(), _ego(m, "h1_0_e")) == 0
    assert "a degenerate chain" in caplog.text
