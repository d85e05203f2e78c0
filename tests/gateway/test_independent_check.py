"""Before a verified trajectory is adopted, an independent polygon check (gateway/independent.py) tests it
against the full occupancy: a verifier that returns a trajectory through an obstacle is caught, the
trajectory is not adopted, VERIFIER_INCONSISTENT is raised on CAN, an error is logged and the scene is
written for ``fsgw replay-scene``."""

import logging
import math
from dataclasses import replace

import numpy as np

import pytest

from gateway.app import Fault
from gateway.cli import main as fsgw
from gateway.config import AdoptionConfig, BudgetMode, Config, ZenohConfig
from verifier import UNLIMITED, Trajectory, Verifier
from tests.scenes import road

from .harness import Loop, static

MAPS = [("straight_2lane_shoulder", "right", 30.0, (80.0, 0.0)), ("urban_crossing", "east_in", 20.0, (70.0, -1.75))]


class ThroughTheObstacle(Verifier):
    """A broken verifier: whenever the real one verifies, it returns instead the ego driving straight on at
    12 m/s or more for 5 s (through the obstacle ahead)."""

    def verify(self, scene, budget=UNLIMITED):
        verdict = super().verify(scene, budget)
        if not verdict.verified:
            return verdict
        it = scene.intended
        n = 51
        run = max(float(it.v[0]), 12.0) * it.dt * np.arange(n)
        on = Trajectory(it.t0, it.dt, it.x[0] + run * math.cos(it.yaw[0]), it.y[0] + run * math.sin(it.yaw[0]),
                        np.full(n, it.yaw[0]), np.full(n, max(float(it.v[0]), 12.0)), np.zeros(n), np.zeros(n))
        return replace(verdict, trajectory=on, failsafe_start_index=n - 1)


def _status_flags(lp) -> int:
    flags = 0
    for o in lp.outputs:
        if o.name == "GatewayStatus":
            flags |= int(o.signals["FaultFlags"])
    return flags


@pytest.mark.parametrize("map_name, lane, s0, obstacle", MAPS)
def test_a_verifier_returning_a_trajectory_through_an_obstacle_is_caught(map_name, lane, s0, obstacle, tmp_path,
                                                                       caplog, capsys):
    cfg = Config(zenoh=ZenohConfig(enabled=False), budget_mode=BudgetMode.MODELLED,
                 adoption=AdoptionConfig(scene_dir=str(tmp_path)))
    broken = ThroughTheObstacle(road(map_name), cfg.params)
    lp = Loop(map_name=map_name, lane=lane, s0=s0, v0=10.0, obstacles=[static(*obstacle)], config=cfg,
              verifier=broken)
    try:
        with caplog.at_level(logging.ERROR, logger="fsgw"):
            cmds = lp.run(12)
        assert lp.gw.active is None                                 # nothing was adopted
        assert all(int(c["Mode"]) == 0 for c in cmds)                # the vehicle is held (STANDSTILL)
        assert lp.gw.stats.inconsistent >= 1
        assert _status_flags(lp) & int(Fault.VERIFIER_INCONSISTENT)
        assert any("not adopted" in r.getMessage() and "obstacle 1" in r.getMessage() for r in caplog.records)
        files = sorted(tmp_path.glob("scene-*.json"))
        assert files
    finally:
        lp.close()
    capsys.readouterr()
    rc = fsgw(["replay-scene", str(files[0])])
    out = capsys.readouterr().out
    assert "recorded trajectory, checked again: the verified trajectory meets obstacle 1" in out
    assert rc == 0 and "its trajectory, checked: no violation" in out      # the real verifier is consistent


def test_the_real_verifier_passes_the_check_in_closed_loop():
    from hil_sim.runner import run_scenario
    from hil_sim.scenario import load_scenario

    seen = []
    r = run_scenario(load_scenario("cut-in"), on_cycle=lambda gw, t, c: seen.append(gw.stats.inconsistent))
    assert not r.collision and seen and seen[-1] == 0
