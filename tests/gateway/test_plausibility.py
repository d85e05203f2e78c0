"""The ego state must be a motion the vehicle can have made (gateway/plausibility.py): a spoofed jump is
rejected and flagged EGO_IMPLAUSIBLE, nothing is verified on it; real driving with sensor noise never is."""

import math

import numpy as np
import pytest

from gateway.app import Fault
from gateway.config import ConfigError, parse_config
from gateway.plausibility import EgoPlausibility

from .harness import Loop, mode_names

P = EgoPlausibility()


def drive(seed, n=500, dt=0.02):
    """A vehicle with random acceleration (|a| <= 8) and curvature (|kappa| <= 0.2), measured with noise."""
    rng = np.random.default_rng(seed)
    x = y = yaw = 0.0
    v = float(rng.uniform(0, 30))
    out = []
    for _ in range(n):
        a, k = rng.uniform(-8, 8), rng.uniform(-0.2, 0.2) * min(1.0, 4.0 / max(v, 0.1))   # |v^2 kappa| ~ grip
        v_new = max(v + a * dt, 0.0)
        ds = 0.5 * (v + v_new) * dt
        x, y, yaw, v = x + ds * math.cos(yaw), y + ds * math.sin(yaw), yaw + k * ds, v_new
        out.append((x + rng.normal(0, 0.05), y + rng.normal(0, 0.05), yaw + rng.normal(0, 0.005),
                    v + rng.normal(0, 0.05)))
    return out


@pytest.mark.parametrize("seed", range(20))
def test_real_driving_with_noise_is_plausible(seed):
    states = drive(seed)
    assert all(P.implausible(a, b, 0.02) is None for a, b in zip(states, states[1:]))


@pytest.mark.parametrize("new, what", [((-30.0, 0.0, 0.0, 10.0), "position"), ((0.2, 0.0, 0.0, 0.0), "speed"),
                                       ((0.2, 0.0, 0.6, 10.0), "heading")])
def test_a_jump_the_vehicle_cannot_make_is_implausible(new, what):
    assert what in P.implausible((0.0, 0.0, 0.0, 10.0), new, 0.02)


def test_the_bounds_grow_with_time():
    assert P.implausible((0.0, 0.0, 0.0, 0.0), (20.0, 0.0, 0.0, 0.0), 0.5) is not None
    assert P.implausible((0.0, 0.0, 0.0, 0.0), (20.0, 0.0, 0.0, 0.0), 2.0) is None    # 0.5 * 12 * 4 = 24 m


def test_configurable_and_checked():
    assert parse_config({"plausibility": {"position_noise": 1.0}}).plausibility.position_noise == 1.0
    with pytest.raises(ConfigError, match="plausibility.a_bound"):
        parse_config({"plausibility": {"a_bound": -1}})
    with pytest.raises(ConfigError, match="plausibility"):
        parse_config({"plausibility": {"nonsense": 1}})


def test_a_spoofed_standstill_behind_the_vehicle_is_rejected_through_can():
    lp = Loop(v0=10.0)
    try:
        lp.warm()
        v = lp.vehicle
        real = {"PosX": v.x, "PosY": v.y, "Yaw": v.yaw, "Speed": v.v, "LonAccel": 0.0, "YawRate": 0.0,
                "Curvature": 0.0}
        spoof = dict(real, PosX=v.x - 30.0, Speed=0.0)
        lp.send_ego = False
        frames = [lp.sender.frame("EgoState", dict(real, TimestampMs=lp.ms())),
                  lp.sender.frame("EgoState", dict(spoof, TimestampMs=lp.ms() + 5))]
        lp.cycle(inject=frames)
        lp.send_ego = True
        assert lp.gw.stats.rejected["implausible"] == 1
        assert "EGO_IMPLAUSIBLE" in lp.gw.last_record.faults and int(Fault.EGO_IMPLAUSIBLE) == 2048
        assert abs(lp.gw.inputs.ego.signals["PosX"] - lp.vehicle.x) < 2.0          # the real one is kept
        cmds = lp.run(10)
        assert mode_names(cmds)[-1] == "NOMINAL" and lp.gw.stats.rejected["implausible"] == 1
    finally:
        lp.close()
