"""A start at the road's edge heading off it: full braking leaves no friction to steer (eq. 17), so the
heading carries the vehicle further out before it turns back. The lateral QP's road bounds allow that
forced excursion (``LateralQP.steer_back``); obstacle bounds never move, judged here against the parked
car's footprint polygon."""

from __future__ import annotations

import numpy as np
import pytest

from verifier import ObjClass, Obstacle, Scene, Verifier
from verifier.failsafe.constraints import Constraints
from verifier.failsafe.context import FailSafeStart, PlanningContext
from tests.scenes import ego_from, lane_trajectory, road
from tests.verifier.independent import footprint

EDGE_GAP = 0.05     # [m] between the body and the road's left edge
HEADING = 0.06      # [rad] towards the edge


def plan_from_the_edge(obstacles=()):
    m = road("straight_2lane_shoulder")
    intended = lane_trajectory(m.lanes["left"], 40.0, 12.0, 0.0)      # gives the route and the occupancy
    ver = Verifier(m)
    ver.verify(Scene(ego_from(intended), tuple(obstacles), intended))
    occ, route = ver.last_occupancy, ver.last_route
    ego_lane, neigh, road_lo, road_hi = ver.routes.corridors(route, 40.0)
    ctx = PlanningContext(route.frame, occ, ego_lane, neigh, road_lo, road_hi, route.lane_spans[-1][2], 0.0, 0.1)
    hw = 0.5 * ver.params.vehicle.width
    x0 = FailSafeStart(k0=0, s=40.0, d=road_hi - hw - EDGE_GAP, psi=HEADING, v=12.0, a=0.0, j=0.0, kappa=0.0,
                       kappa_dot=0.0)
    fs, why = ver.planner.plan(ctx, x0)
    return ver, ctx, x0, fs, why


def test_braking_from_the_edge_is_allowed_the_excursion_its_heading_forces():
    ver, ctx, x0, fs, why = plan_from_the_edge()
    assert fs is not None, why
    hw = 0.5 * ver.params.vehicle.width
    off = ver.planner.lat.offsets
    psi = fs.trajectory.yaw - ctx.ref.heading_at(fs.s)
    out = np.max(fs.d[:, None] + off[None, :] * psi[:, None]) - (ctx.road_hi - hw)
    assert out > EDGE_GAP                                     # it does leave the road: the heading forces it
    lon = ver.planner.emergency_braking(x0, ver.planner.braking_limit(ctx, x0))
    forced = ver.planner.lat.steer_back(np.array([x0.d, x0.psi, x0.kappa, x0.kappa_dot]), lon.v, lon.a,
                                        ctx.ref.curvature_at(lon.s), -1.0).max() - (ctx.road_hi - hw)
    assert out <= max(forced, 0.0) + 0.01 + ver.params.failsafe.residual_tolerance     # and no further


def test_without_the_allowance_there_is_no_braking_fail_safe(monkeypatch):
    def held(self, ctx, x0, lon):
        d0c = x0.d + self.lat.offsets * x0.psi
        return d0c, d0c

    monkeypatch.setattr(Constraints, "_forced_excursion", held)
    _, _, _, fs, why = plan_from_the_edge()
    assert fs is None and "brake: lateral" in why


@pytest.mark.parametrize("ahead", [4.0, 8.0, 12.0])
def test_the_allowance_is_the_roads_never_an_obstacles(ahead):
    """A car parked just beyond the edge beside the braking path: whatever is planned keeps off it."""
    car = Obstacle(3, ObjClass.STATIC, 0.0, 40.0 + ahead, 5.25 + 0.25 + 0.95, 0.0, 0.0, 4.5, 1.9)
    ver, ctx, x0, fs, why = plan_from_the_edge([car])
    if fs is None:
        assert "brake:" in why
        return
    vp = ver.params.vehicle
    parked = footprint(car.x - 0.5 * car.length, car.y, 0.0, car.length, car.width, 0.0)
    tr = fs.trajectory
    for x, y, yaw in zip(tr.x, tr.y, tr.yaw, strict=True):
        assert not footprint(x, y, yaw, vp.length, vp.width, vp.rear_overhang).intersects(parked)
