"""Safe distance (eq. 2-4), evasive distance (eq. 5-7) and the secant approximation (eq. 25-26)."""

from __future__ import annotations

import math

import numpy as np


def remaining_speed(v_b: float, a_b: float, delta_brake: float) -> float:
    """v_b*: speed of the leader after braking for delta_brake (eq. 3)."""
    a_b = abs(a_b)
    return v_b - a_b * delta_brake if delta_brake <= v_b / a_b else 0.0


def case1_applies(v_ego: float, v_b: float, a_ego: float, a_b: float, delta_brake: float) -> bool:
    """Condition (2): the leader brakes weaker than the ego and stops later."""
    a_ego, a_b = abs(a_ego), abs(a_b)
    vs = remaining_speed(v_b, a_b, delta_brake)
    return a_b < a_ego and vs < v_ego and v_ego / a_ego < vs / a_b


def safe_distance(v_ego: float, v_b: float, a_ego: float, a_b: float, delta_brake: float) -> float:
    """Δ_safe (eq. 4): least gap so that the braking ego never hits a leader braking at a_b."""
    a_ego, a_b = abs(a_ego), abs(a_b)
    if case1_applies(v_ego, v_b, a_ego, a_b, delta_brake):
        return ((v_b - a_b * delta_brake - v_ego) ** 2 / (-2 * (a_b - a_ego)) - v_b * delta_brake
                + 0.5 * a_b * delta_brake ** 2 + v_ego * delta_brake)
    return v_ego ** 2 / (2 * a_ego) - v_b ** 2 / (2 * a_b) + v_ego * delta_brake


def ego_braking_distance(v: float | np.ndarray, a_ego: float, delta_brake: float) -> float | np.ndarray:
    """The ego part of case 2 of eq. 4: v^2 / (2|a|) + v δ_brake (convex in v; a float or an array)."""
    return v * v / (2 * abs(a_ego)) + v * delta_brake


def evasive_time(d_eva: float, a_lat: float, delta_steer: float) -> float:
    """t_eva (eq. 5): time to move d_eva sideways at lateral acceleration a_lat, after δ_steer."""
    return math.sqrt(2 * max(d_eva, 0.0) / a_lat) + delta_steer


def leader_travel(v_b: float, a_b: float, t_eva: float) -> float:
    """Δs_b (eq. 6): distance the leader covers while braking during t_eva."""
    a_b = abs(a_b)
    t_b = min(t_eva, v_b / a_b)
    return v_b * t_b - 0.5 * a_b * t_b ** 2


def evasive_distance(v_ego: float, v_b: float, a_b: float, t_eva: float) -> float:
    """Δ_eva (eq. 7): least gap to swerve fully into the adjacent lane before reaching the leader."""
    return v_ego * t_eva - leader_travel(v_b, a_b, t_eva)


def secants(a_ego: float, delta_brake: float, v_max: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Secant lines g_i(v) = alpha_i v + beta_i of the ego braking distance on [0, v_max] (eq. 25).

    The secant of a convex function lies above it on its interval, so max_i g_i >= D on [0, v_max]
    and ``s + g_i(v) <= s_b`` for all i implies ``s + D(v) <= s_b`` (eq. 26). Breakpoints are spaced
    uniformly in v: the secant error of the quadratic, (Δv)^2 / (8 |a|), is then equal on every piece.
    """
    v = np.linspace(0.0, v_max, count + 1)
    D = ego_braking_distance(v, a_ego, delta_brake)
    alpha = np.diff(D) / np.diff(v)
    beta = D[:-1] - alpha * v[:-1]
    return alpha, beta


def secant_bound(v, alpha: np.ndarray, beta: np.ndarray):
    """max_i g_i(v): the piecewise-linear over-approximation of the ego braking distance."""
    v = np.asarray(v, dtype=float)
    return np.max(alpha[:, None] * v.reshape(1, -1) + beta[:, None], axis=0).reshape(v.shape)
