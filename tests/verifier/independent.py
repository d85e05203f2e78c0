"""INDEPENDENT collision checks for the tests.

``violation``: the gateway's independent check (gateway/independent.py: footprint polygons against the full
occupancy, with its own reading of the assumptions' cut-in rule). ``collisions``: the plain polygon test
of a footprint along any trajectory against every box (no rule at all: stricter than the assumptions), for
properties phrased without the rules."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon
from shapely.strtree import STRtree


def footprint(x: float, y: float, yaw: float, length: float, width: float, rear_overhang: float) -> Polygon:
    c, s = np.cos(yaw), np.sin(yaw)
    front = length - rear_overhang
    pts = [(-rear_overhang, -width / 2), (front, -width / 2), (front, width / 2), (-rear_overhang, width / 2)]
    return Polygon([(x + c * u - s * w, y + s * u + c * w) for u, w in pts])


def box_polygon(frame, s_lo, s_hi, d_lo, d_hi, n=12) -> Polygon:
    ss = np.linspace(s_lo, s_hi, n)
    dd = np.linspace(d_lo, d_hi, 4)
    ring_s = np.r_[ss, np.full(4, s_hi), ss[::-1], np.full(4, s_lo)]
    ring_d = np.r_[np.full(n, d_lo), dd, np.full(n, d_hi), dd[::-1]]
    x, y = frame.to_cartesian(ring_s, ring_d)
    return Polygon(np.c_[x, y]).buffer(0)


def violation(verifier, verdict, scene):
    """The gateway's independent check of a verified trajectory against the verifier's full occupancy."""
    from gateway.independent import IndependentCheck

    key = (id(verifier.road), verifier.params)
    check = _CHECKS.get(key)
    if check is None:
        check = _CHECKS[key] = IndependentCheck(verifier.road, verifier.params)
    return check.check(verdict.trajectory, verifier.full_occupancy(), verifier.last_route.frame, scene)


_CHECKS: dict = {}


def collisions(traj, occ, frame, vehicle, t0: float, dt: float, substeps: int = 4):
    """Times at which the ego footprint along ``traj`` (interpolated) meets any occupancy of that interval."""
    hits = []
    n = len(traj)
    for i in range(n - 1):
        for j in range(substeps + 1):
            t = traj.t0 + (i + j / substeps) * traj.dt
            k = int(np.floor((t - t0) / dt + 1e-9))
            ks = [k] if j not in (0, substeps) else [k - 1, k]
            st = traj.sample(t)
            fp = footprint(st["x"], st["y"], st["yaw"], vehicle.length, vehicle.width, vehicle.rear_overhang)
            for kk in ks:
                if kk < 0 or kk >= occ.steps:
                    continue
                sl = occ.interval(kk, kk + 1)
                polys = []
                for r in range(sl.start, sl.stop):
                    polys.append(box_polygon(frame, occ.s_lo[r], occ.s_hi[r], occ.d_lo[r], occ.d_hi[r]))
                if not polys:
                    continue
                tree = STRtree(polys)
                if any(polys[q].intersects(fp) for q in tree.query(fp)):
                    hits.append(t)
    return hits
