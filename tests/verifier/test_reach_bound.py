"""Boxes beyond the ego's reach are left out of the prediction (Verifier._reach_bound): it must change no
verdict, and every box it leaves out must lie beyond the verified trajectory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from verifier import ObjClass, Obstacle, Params, Scene, Verifier
from tests.scenes import ego_from, lane_trajectory, road

LANES = ("lane0", "lane1", "lane2")


class Unpruned(Verifier):
    """The same verifier with every box kept."""

    def _reach_bound(self, s, v, n, steps, k_min):
        return np.full(steps, np.inf)


def platoon_scenes(seed: int, count: int):
    """Cars on all three lanes of the curved road (a platoon per lane), the ego behind or among them."""
    m = road("curved_3lane")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        ego_lane = m.lanes[LANES[int(rng.integers(3))]]
        s0 = float(rng.uniform(5.0, 120.0))
        v0 = float(rng.uniform(0.0, 18.0))
        intended = lane_trajectory(ego_lane, s0, v0, float(rng.uniform(-2.0, 2.0)), v_max=ego_lane.speed_limit)
        obs = []
        if len(out) % 3 == 0:
            # open road ahead of a fast ego: faster cars ahead in the other lanes only (verifiable at speed,
            # so the verified trajectory runs far and close to boxes that early intervals may leave out)
            ego_lane = m.lanes["lane1"]
            v0 = float(rng.uniform(12.0, 18.0))
            intended = lane_trajectory(ego_lane, s0, v0, float(rng.uniform(0.0, 1.5)), v_max=ego_lane.speed_limit)
            for lid in ("lane0", "lane2"):
                lane = m.lanes[lid]
                s = s0 + float(rng.uniform(15.0, 40.0))
                while s < lane.length - 10.0:
                    x, y = lane.frame.to_cartesian(s, 0.0)
                    obs.append(Obstacle(len(obs), ObjClass.CAR, 0.0, float(x), float(y),
                                        float(lane.frame.heading_at(s)), v0 + float(rng.uniform(1.0, 4.0)), 4.5, 1.9))
                    s += float(rng.uniform(20.0, 60.0))
            out.append(Scene(ego_from(intended), tuple(obs), intended))
            continue
        for lid in LANES:
            lane = m.lanes[lid]
            if rng.uniform() < 0.5:          # a platoon: only its nearest cars bind
                v = float(rng.uniform(5.0, lane.speed_limit))
                s = float(rng.uniform(s0 - 40.0, s0 + 30.0))
                gaps = lambda: float(rng.uniform(15.0, 45.0))        # noqa: E731
            else:                            # a few cars anywhere ahead, some slow or stopped
                s = s0 + float(rng.uniform(10.0, 90.0))
                gaps = lambda: float(rng.uniform(20.0, 120.0))       # noqa: E731
            while s < lane.length - 10.0 and len(obs) < 40:
                v = float(rng.uniform(5.0, lane.speed_limit)) if rng.uniform() < 0.7 else float(rng.uniform(0, 3))
                if (abs(s - s0) > 8.0 or lane is not ego_lane) and s > 0:
                    x, y = lane.frame.to_cartesian(s, 0.0)
                    obs.append(Obstacle(len(obs), ObjClass.CAR, 0.0, float(x), float(y),
                                        float(lane.frame.heading_at(s)), v, 4.5, 1.9))
                s += gaps()
        out.append(Scene(ego_from(intended), tuple(obs), intended))
    return m, out


def slow_but_exact(params: Params) -> Params:
    """No OSQP time limits: the comparison must not depend on this machine's load."""
    return dataclasses.replace(params, solver=dataclasses.replace(
        params.solver, osqp_time_limit=10.0, osqp_time_limit_brake=10.0, osqp_time_limit_after_fail=10.0))


def test_leaving_out_unreachable_boxes_changes_no_verdict():
    m, scenes = platoon_scenes(4, 40)
    p = slow_but_exact(Params())
    pruned, full = Verifier(m, p), Unpruned(m, p)
    verified = dropped = 0
    for sc in scenes:
        a, b = pruned.verify(sc), full.verify(sc)
        assert (a.verified, a.failsafe_start_index) == (b.verified, b.failsafe_start_index), (a.reason, b.reason)
        if a.verified:
            verified += 1
            assert a.failsafe.maneuver == b.failsafe.maneuver
            assert np.max(np.abs(a.trajectory.x - b.trajectory.x)) < 0.05
            assert np.max(np.abs(a.trajectory.y - b.trajectory.y)) < 0.05
        dropped += len(full.last_occupancy) - len(pruned.last_occupancy)
    assert verified >= 10            # the comparison covers verified trajectories, not only refusals
    assert dropped > 0               # and the pruning did leave boxes out


def test_every_box_left_out_lies_beyond_the_verified_trajectory():
    m, scenes = platoon_scenes(9, 30)
    v = Verifier(m)
    vp = v.params.vehicle
    checked = 0
    for sc in scenes:
        verdict = v.verify(sc)
        if not verdict.verified:
            continue
        used, full = v.last_occupancy, v.full_occupancy()
        frame = v.last_route.frame
        s, _, ok = frame.to_curvilinear(verdict.trajectory.x, verdict.trajectory.y)
        assert np.all(ok)
        front = s + vp.wheelbase + vp.circle_radius        # the foremost circle's edge, every step
        kept = {(int(k), round(float(lo), 9)) for k, lo in zip(used.step, used.s_lo)}
        for k, lo in zip(full.step, full.s_lo):
            if (int(k), round(float(lo), 9)) in kept or k + 1 >= len(front):
                continue
            assert lo > max(front[k], front[k + 1]), f"a box at interval {k} left out within reach"
            checked += 1
    assert checked > 100


def test_full_occupancy_before_any_verification_is_none():
    assert Verifier(road("curved_3lane")).full_occupancy() is None


@pytest.mark.parametrize("k_min", [0, 1, 10])
def test_reach_bound_covers_every_failsafe_and_keeps_terminal_intervals(k_min):
    """Below the bound: a fail-safe from ANY state k0 of the intended trajectory accelerating at a_lon_max
    (the fastest motion the QP box allows), with its foremost circle. Intervals that can be the last of a
    fail-safe keep every box (distant leaders bound eq. 4)."""
    v = Verifier(road("curved_3lane"))
    fp, vp = v.params.failsafe, v.params.vehicle
    N = fp.steps
    rng = np.random.default_rng(k_min)
    for _ in range(20):
        n = int(rng.integers(2, 52))
        speed = np.clip(np.cumsum(rng.normal(0.0, 0.4, n)) + rng.uniform(0.0, 25.0), 0.0, 30.0)
        s = 10.0 + np.concatenate(([0.0], np.cumsum(0.5 * (speed[:-1] + speed[1:]) * fp.dt)))
        steps = n - 1 + N
        bound = v._reach_bound(s, speed, n, steps, k_min)
        k_term = k_min + N - 1
        assert np.all(np.isinf(bound[k_term:])) and np.all(np.isfinite(bound[:k_term]))
        tau = fp.dt * np.arange(N + 1)
        for k0 in range(n):
            rear = s[k0] + speed[k0] * tau + 0.5 * vp.a_lon_max * tau ** 2
            fore = rear + vp.wheelbase + vp.circle_radius
            for i in range(N):                     # interval k0 + i spans states k0 + i and k0 + i + 1
                k = k0 + i
                if k < k_term:
                    assert bound[k] >= max(fore[i], fore[i + 1]), (k0, i)
        # the intended trajectory itself
        fore = s + vp.wheelbase + vp.circle_radius
        for k in range(min(n - 1, k_term)):
            assert bound[k] >= max(fore[k], fore[k + 1])
