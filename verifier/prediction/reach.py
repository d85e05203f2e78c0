"""The 1-D reach formulas of the set-based prediction (T-RO 2021 Sec. II): how far along its lane a road
user can have travelled at least and at most after time t, and the radius a pedestrian can reach."""

from __future__ import annotations

import math

import numpy as np


def closest_distance(v0, t, a_max, backward=False):
    """ξ_closest(t): least distance travelled along the lane by full braking, no backward driving."""
    v0 = np.asarray(v0, dtype=float)
    t = np.asarray(t, dtype=float)
    if backward:
        return v0 * t - 0.5 * a_max * t * t
    v = np.maximum(v0, 0.0)
    t1 = np.minimum(t, v / a_max)
    return v * t1 - 0.5 * a_max * t1 * t1


def furthest_distance(v0, t, a_max, v_switch, v_max):
    """ξ_furthest(t): full acceleration up to v_s, then a_max*v_s/v up to v_max, then constant v_max."""
    # per-obstacle terms stay in their own (smaller) shapes; only the t-dependent ones broadcast
    v0, t, a_max, v_switch, v_max = (np.asarray(q, dtype=float) for q in (v0, t, a_max, v_switch, v_max))
    v0 = np.maximum(v0, 0.0)
    vm = np.maximum(v_max, v0)                      # a faster observation already dropped the cap
    v1 = np.minimum(np.maximum(v0, np.minimum(v_switch, vm)), vm)
    t1 = (v1 - v0) / a_max
    with np.errstate(invalid="ignore", divide="ignore"):
        av = a_max * v_switch
        t2 = np.where(np.isfinite(vm), t1 + (vm * vm - v1 * v1) / (2 * av), np.inf)
        t2 = np.where(v1 >= vm, t1, t2)
        ta = np.minimum(t, t1)
        out = v0 * ta + 0.5 * a_max * ta * ta
        tb = np.clip(t - t1, 0.0, np.maximum(t2 - t1, 0.0))
        vb = np.sqrt(v1 * v1 + 2 * av * tb)
        phase2 = np.where(np.isfinite(av) & (tb > 0), (vb ** 3 - v1 ** 3) / (3 * av), 0.0)
        out = out + phase2
        v_end2 = np.where(tb > 0, vb, v1)
        tc = np.maximum(t - np.maximum(t2, t1), 0.0)
        out = out + np.where(tc > 0, v_end2 * tc, 0.0)
    return out


def pedestrian_reach(v0, t, a_max, v_max):
    """Radius bound of a pedestrian's reachable disc around its start: speed capped at v_max."""
    v0 = abs(float(v0))
    t = np.asarray(t, dtype=float)
    if not math.isfinite(v_max) or v0 >= v_max:
        return v0 * t + 0.5 * a_max * t * t if not math.isfinite(v_max) else v0 * t
    t1 = (v_max - v0) / a_max
    ta = np.minimum(t, t1)
    return v0 * ta + 0.5 * a_max * ta * ta + v_max * np.maximum(t - t1, 0.0)


def capped_reach(v0, t, a_max, cap):
    if not math.isfinite(cap):
        return v0 * t + 0.5 * a_max * t * t
    t1 = max(0.0, (cap - v0) / a_max)
    ta = np.minimum(t, t1)
    return v0 * ta + 0.5 * a_max * ta * ta + max(cap, v0) * np.maximum(t - t1, 0.0)
