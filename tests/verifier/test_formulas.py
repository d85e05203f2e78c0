"""Every formula against values computed by hand (comments show the arithmetic)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from verifier import lateral, longitudinal
from verifier.prediction import closest_distance, furthest_distance, pedestrian_reach
from verifier.safe_distance import (case1_applies, ego_braking_distance, evasive_distance, evasive_time,
                                    leader_travel, remaining_speed, safe_distance, secant_bound, secants)


# ------------------------------------------------------------------ eq. 2-4 safe distance
def test_safe_distance_case2_hand_value():
    # v_ego = 20, v_b = 10, |a| = 8 both, δ = 0.3: 400/16 - 100/16 + 20*0.3 = 25 - 6.25 + 6 = 24.75
    assert not case1_applies(20, 10, 8, 8, 0.3)
    assert safe_distance(20, 10, 8, 8, 0.3) == pytest.approx(24.75)


def test_safe_distance_case1_hand_value():
    # |a_b| = 4 < |a_ego| = 8, v_b = 15, v_ego = 20, δ = 0.3: v_b* = 15 - 1.2 = 13.8 < 20 and
    # 20/8 = 2.5 < 13.8/4 = 3.45, so case 1: (15 - 1.2 - 20)^2 / (-2 (4 - 8)) - 15*0.3 + 0.5*4*0.09 + 20*0.3
    # = 38.44 / 8 - 4.5 + 0.18 + 6 = 6.485
    assert remaining_speed(15, 4, 0.3) == pytest.approx(13.8)
    assert case1_applies(20, 15, 8, 4, 0.3)
    assert safe_distance(20, 15, 8, 4, 0.3) == pytest.approx(6.485)


def test_remaining_speed_stops():
    # v_b = 1, |a_b| = 8, δ = 0.3: braking for 0.3 s would need 2.4 m/s, so v_b* = 0 (eq. 3, second case)
    assert remaining_speed(1.0, 8.0, 0.3) == 0.0


def test_safe_distance_is_sufficient_by_simulation():
    # independent check of eq. 4: simulate leader braking at a_b, ego reacting after δ then braking at a_ego
    rng = np.random.default_rng(3)
    for _ in range(200):
        v_e, v_b = rng.uniform(0, 30, 2)
        a_e, a_b, dl = 8.0, float(rng.uniform(8, 10)), 0.3
        gap = safe_distance(v_e, v_b, a_e, a_b, dl)
        t = np.linspace(0, 10, 20001)
        s_b = np.where(t < v_b / a_b, v_b * t - 0.5 * a_b * t * t, v_b ** 2 / (2 * a_b)) + max(gap, 0) + 1e-6
        tb = np.clip(t - dl, 0, v_e / a_e)
        s_e = v_e * np.minimum(t, dl) + np.where(t > dl, v_e * tb - 0.5 * a_e * tb * tb, 0)
        assert np.all(s_e <= s_b + 1e-6)


# ------------------------------------------------------------------ eq. 5-7 evasive distance
def test_evasive_distance_hand_value():
    # d_eva = 3, a_lat = 6, δ_steer = 0.3: t_eva = sqrt(2*3/6) + 0.3 = 1.3
    t_eva = evasive_time(3.0, 6.0, 0.3)
    assert t_eva == pytest.approx(1.3)
    # leader v_b = 10, |a_b| = 8: t_b = min(1.3, 1.25) = 1.25, Δs_b = 12.5 - 0.5*8*1.5625 = 6.25
    assert leader_travel(10.0, 8.0, t_eva) == pytest.approx(6.25)
    # Δ_eva(20) = 20*1.3 - 6.25 = 19.75
    assert evasive_distance(20.0, 10.0, 8.0, t_eva) == pytest.approx(19.75)


# ------------------------------------------------------------------ eq. 25-26 secants
def test_single_secant_hand_value():
    # one secant of D(v) = v^2/16 + 0.3 v on [0, 40]: slope D(40)/40 = 2.5 + 0.3 = 2.8, offset 0
    alpha, beta = secants(8.0, 0.3, 40.0, 1)
    assert alpha[0] == pytest.approx(2.8)
    assert beta[0] == pytest.approx(0.0)


def test_secants_overapproximate_and_tangents_would_not():
    alpha, beta = secants(8.0, 0.3, 40.0, 8)
    v = np.linspace(0, 40, 4001)
    D = ego_braking_distance(v, 8.0, 0.3)
    g = secant_bound(v, alpha, beta)
    assert np.all(g >= D - 1e-9)                  # secants: sound upper bound
    # and tight: 8 pieces of 5 m/s, error (5^2) / (8 * 8) = 0.39 m at each piece's middle
    assert np.max(g - D) == pytest.approx(25 / 64, rel=1e-3)
    # the breakpoints are exact
    vb = np.linspace(0, 40, 9)
    assert np.allclose(secant_bound(vb, alpha, beta), ego_braking_distance(vb, 8.0, 0.3))
    # a tangent at v = 20 lies BELOW D elsewhere: it would under-approximate (unsafe)
    slope = 20 / 8 + 0.3
    tangent = ego_braking_distance(20.0, 8.0, 0.3) + slope * (v - 20)
    assert np.any(tangent < D - 1e-3)


# ------------------------------------------------------------------ occupancy bounds (SPOT)
def test_closest_distance_hand_values():
    # v0 = 10, a = 8: t = 1 -> 10 - 4 = 6; t = 2 stops at 10/8 = 1.25 s: 12.5 - 6.25 = 6.25
    assert closest_distance(10.0, 1.0, 8.0) == pytest.approx(6.0)
    assert closest_distance(10.0, 2.0, 8.0) == pytest.approx(6.25)
    # observed backward driving drops the assumption: 10*2 - 0.5*8*4 = 4... with v0 = -1: -2 - 16 = -18
    assert closest_distance(-1.0, 2.0, 8.0, backward=True) == pytest.approx(-18.0)


def test_furthest_distance_hand_values():
    # no switching speed: v0 = 0, a = 8, v_max = 20, t = 3: 2.5 s to v_max (25 m) then 0.5 s at 20 -> 35
    assert furthest_distance(0.0, 3.0, 8.0, math.inf, 20.0) == pytest.approx(35.0)
    # engine power: v0 = 0, a = 2, v_s = 4, no cap, t = 4: 2 s to v_s (4 m); then v^2 = 16 + 2*2*4*2 = 48,
    # distance (48^1.5 - 64) / (3*2*4) = (332.554 - 64) / 24 = 11.1898 -> 15.1898
    assert furthest_distance(0.0, 4.0, 2.0, 4.0, math.inf) == pytest.approx(4 + (48 ** 1.5 - 64) / 24)
    # already above v_max (violation observed): keeps its speed at least
    assert furthest_distance(30.0, 1.0, 8.0, 7.0, 20.0) >= 30.0


def test_furthest_distance_matches_ode():
    # the piecewise closed form against integrating a = a_max min(1, v_s/v), capped at v_max
    v0, a, vs, vm = 3.0, 6.0, 7.32, 18.0

    def f(_, y):
        v = y[1]
        acc = 0.0 if v >= vm else a * min(1.0, vs / max(v, 1e-9))
        return [v, acc]

    sol = solve_ivp(f, (0, 6), [0.0, v0], max_step=1e-3, rtol=1e-9, atol=1e-9, dense_output=True)
    for t in (0.5, 1.0, 2.0, 4.0, 6.0):
        assert furthest_distance(v0, t, a, vs, vm) == pytest.approx(sol.sol(t)[0], abs=2e-3)


def test_pedestrian_reach_hand_value():
    # v0 = 1.5, a = 0.6, v_max = 2, t = 2: 0.8333 s to v_max: 1.25 + 0.2083 + 2 * 1.1667 = 3.7917
    assert pedestrian_reach(1.5, 2.0, 0.6, 2.0) == pytest.approx(1.5 * (0.5 / 0.6) + 0.3 * (0.5 / 0.6) ** 2
                                                                 + 2 * (2 - 0.5 / 0.6))


# ------------------------------------------------------------------ discretisation
def test_longitudinal_discretisation_is_exact():
    dt = 0.1
    A, B = longitudinal.discretisation(dt)
    x0 = np.array([1.0, 2.0, -3.0, 4.0])
    u = 7.0
    # exact solution of s'''' = u over dt
    s = x0[0] + x0[1] * dt + x0[2] * dt ** 2 / 2 + x0[3] * dt ** 3 / 6 + u * dt ** 4 / 24
    v = x0[1] + x0[2] * dt + x0[3] * dt ** 2 / 2 + u * dt ** 3 / 6
    a = x0[2] + x0[3] * dt + u * dt ** 2 / 2
    j = x0[3] + u * dt
    assert np.allclose(A @ x0 + B * u, [s, v, a, j])


def test_lateral_discretisation_matches_integration():
    dt, v, kref = 0.1, 12.0, 0.01
    A, B, e = lateral.discretisation(dt, v, kref)
    x0 = np.array([0.5, 0.02, 0.004, -0.01])
    u = 0.3

    def f(_, x):
        d, psi, k, kd = x
        return [v * psi, v * (k - kref), kd, u]

    sol = solve_ivp(f, (0, dt), x0, rtol=1e-12, atol=1e-12)
    assert np.allclose(A @ x0 + B * u + e, sol.y[:, -1], atol=1e-10)


def test_curvature_limit_eq17():
    # v = 10, a = 6, a_max = 8: sqrt(64 - 36) / 100 = 0.0529 (below kappa_max 0.2)
    assert lateral.curvature_limit(np.array([10.0]), np.array([6.0]), 8.0, 0.2)[0] == pytest.approx(
        math.sqrt(28) / 100)
    # slow: the steering limit binds
    assert lateral.curvature_limit(np.array([1.0]), np.array([0.0]), 8.0, 0.2)[0] == pytest.approx(0.2)
