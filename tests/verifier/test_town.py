"""The verifier on a map with many lanes (a synthetic grid town): routes everywhere, crossing traffic."""

from __future__ import annotations

import numpy as np

from verifier import ObjClass, Obstacle, Scene, Verifier
from tests.scenes import ego_from, grid_town, lane_trajectory

from .independent import violation


def test_grid_town_verifies_and_sees_crossing_traffic():
    m = grid_town(4)                                  # 48 lanes, 16 crossings
    v = Verifier(m)
    assert v.prepare() >= len(m.lanes)
    lane = m.lanes["h1_0_e"]                          # east-bound on the second row, crossing at x = 100
    intended = lane_trajectory(lane, 10.0, 10.0, 0.0, v_max=lane.speed_limit)
    free = v.verify(Scene(ego_from(intended), (), intended))
    assert free.verified and free.failsafe_start_index == len(intended) - 1, free.reason
    # a car on the crossing road, north-bound towards the ego's path: its lane-following occupancy must
    # reach the ego's lane at the crossing, and the verdict must respect it (independent polygon check)
    cross = m.lanes["v1_0_n"]
    x, y = cross.frame.to_cartesian(70.0, 0.0)
    car = Obstacle(1, ObjClass.CAR, 0.0, float(x), float(y), float(cross.frame.heading_at(70.0)), 10.0, 4.5, 1.9)
    verdict = v.verify(Scene(ego_from(intended), (car,), intended))
    occ = v.full_occupancy()
    assert len(occ) > 0
    # boxes of the crossing car lie on the ego's path (|d| small) near the crossing (s ~ 90..110)
    on_path = (np.abs(0.5 * (occ.d_lo + occ.d_hi)) < 3.0) & (occ.s_hi > 85.0) & (occ.s_lo < 115.0)
    assert np.any(on_path)
    if verdict.verified:
        assert violation(v, verdict, Scene(ego_from(intended), (car,), intended)) is None
        # the ego may not drive through the crossing while the car can be there: it stops before it
        s_end, _, _ = v.last_route.frame.to_curvilinear(verdict.trajectory.x[-1], verdict.trajectory.y[-1])
        assert verdict.failsafe_start_index < len(intended) - 1 or s_end[0] < 95.0
