"""An INDEPENDENT collision check: shapely polygons of the ego's rectangular footprint along a trajectory
against the occupancy boxes drawn as polygons in the map frame. It shares no code with the verifier's
constraint extraction (three circles, s/d bounds); it uses only the frame's (s, d) -> (x, y) map to draw
the boxes, which is geometry, not a constraint."""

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


def collisions(traj, occ, frame, vehicle, t0: float, dt: float, substeps: int = 4, exempt_followers=True):
    """Times at which the ego footprint along ``traj`` (interpolated) meets an occupancy of that interval.

    Legal followers are exempt (a rear-end collision would be theirs): rows of lane-following along the
    path whose least position is behind the ego's centre at that time.
    """
    hits = []
    n = len(traj)
    for i in range(n - 1):
        for j in range(substeps + 1):
            t = traj.t0 + (i + j / substeps) * traj.dt
            k = int(np.floor((t - t0) / dt + 1e-9))
            ks = [k] if j not in (0, substeps) else [k - 1, k]
            st = traj.sample(t)
            fp = footprint(st["x"], st["y"], st["yaw"], vehicle.length, vehicle.width, vehicle.rear_overhang)
            cx = st["x"] + np.cos(st["yaw"]) * vehicle.center_offset
            cy = st["y"] + np.sin(st["yaw"]) * vehicle.center_offset
            s_c, _, _ = frame.to_curvilinear(cx, cy)
            for kk in ks:
                if kk < 0 or kk >= occ.steps:
                    continue
                sl = occ.interval(kk, kk + 1)
                polys = []
                for r in range(sl.start, sl.stop):
                    if exempt_followers and occ.follow[r] and occ.s_lo[r] < s_c[0]:
                        continue
                    polys.append(box_polygon(frame, occ.s_lo[r], occ.s_hi[r], occ.d_lo[r], occ.d_hi[r]))
                if not polys:
                    continue
                tree = STRtree(polys)
                if any(polys[q].intersects(fp) for q in tree.query(fp)):
                    hits.append(t)
    return hits
