"""Occupancy sets against hand-computed bounds (straight road: lane arc length = reference s)."""

import math

import numpy as np
import pytest

from verifier import CurvilinearFrame, ObjClass, Obstacle, PredictionParams
from verifier.errors import InputError, ParameterError
from verifier.prediction import Predictor

from tests.scenes import road

M = 0.05   # frame margin: every box edge is widened by it (slab tables add it once more for lanes)


@pytest.fixture(scope="module")
def straight():
    m = road("straight_2lane_shoulder")
    ref = CurvilinearFrame(m.lanes["right"].centerline, band=25.0)
    return m, Predictor(m, ref, PredictionParams())


def boxes_of(occ, k, obj_index):
    sl = occ.interval(k, k + 1)
    sel = occ.obs[sl] == obj_index
    return np.stack([occ.s_lo[sl][sel], occ.s_hi[sl][sel], occ.d_lo[sl][sel], occ.d_hi[sl][sel]], axis=1)


def test_lane_following_car_hand_bounds(straight):
    m, P = straight
    car = Obstacle(1, ObjClass.CAR, 0.0, 100.0, 0.0, 0.0, 10.0, 4.0, 2.0)
    occ = P.predict((car,), 0.0, 0.1, 40)
    # interval k = 29: t in [2.9, 3.0]. closest: stops after 1.25 s at 6.25 m -> rear 100 + 6.25 - 2 = 104.25
    # furthest at 3.0 s: v_s = 7.32 < v0 so a = 8*7.32/v from 10 m/s, capped at 16.7*1.2 = 20.04 m/s:
    # v(t)^2 = 100 + 2*8*7.32 t -> reaches 20.04 at t = (20.04^2 - 100)/117.12 = 2.575 s;
    # distance (20.04^3 - 1000)/(3*58.56) + 20.04*(3 - 2.575) = 40.02 + 8.52 = 48.54 -> front 100 + 48.54 + 2
    b = boxes_of(occ, 29, 0)
    own = b[np.argmin(np.abs(b[:, 2] + 1.75))]        # the box on its own lane (d in [-1.75, 1.75])
    vm = 16.7 * 1.2
    t1 = (vm ** 2 - 100) / (2 * 8 * 7.32)
    far = (vm ** 3 - 1000) / (3 * 8 * 7.32) + vm * (3 - t1)
    assert own[0] == pytest.approx(104.25 - M, abs=1.0 + 1e-6)          # slab resolution 1 m
    assert own[0] <= 104.25 - M                                      # never tighter than the truth
    assert own[1] >= 100 + far + 2 - 1e-6
    assert own[1] <= 100 + far + 2 + 1.0 + M
    assert own[2] == pytest.approx(-1.75 - M) and own[3] == pytest.approx(1.75 + M)   # the frame margin once
    # legal lane changes: the left lane and not the shoulder (others do not drive on it)
    lanes = sorted(round(float(x), 1) for x in b[:, 2])
    assert lanes == [round(-1.75 - M, 1), round(1.75 - M, 1)]
    # M1 limits the lateral spread at the start: at k = 0 the box hugs the car (no lane change yet)
    b0 = boxes_of(occ, 0, 0)
    assert b0[:, 2].min() == pytest.approx(-1.0 - 0.5 * 8 * 0.1 ** 2 - M, abs=1e-6)
    assert b0[:, 3].max() == pytest.approx(1.0 + 0.5 * 8 * 0.1 ** 2 + M, abs=1e-6)


def test_violated_speed_assumption_is_dropped(straight):
    _, P = straight
    legal = Obstacle(1, ObjClass.CAR, 0.0, 100.0, 0.0, 0.0, 15.0, 4.0, 2.0)
    fast = Obstacle(1, ObjClass.CAR, 0.0, 100.0, 0.0, 0.0, 25.0, 4.0, 2.0)    # above 16.7 * 1.2
    a = boxes_of(P.predict((legal,), 0.0, 0.1, 50), 49, 0)[:, 1].max()
    b = boxes_of(P.predict((fast,), 0.0, 0.1, 50), 49, 0)[:, 1].max()
    # the fast one keeps accelerating (engine-power law, no cap): 25 m/s -> more than 25 * 5 m
    assert b > 100 + 125
    assert a < 100 + 2 + 5 * 20.04 + 2


def test_static_obstacle_is_its_footprint(straight):
    _, P = straight
    st = Obstacle(3, ObjClass.STATIC, 0.0, 50.0, 0.5, 0.0, 0.0, 4.0, 2.0)
    occ = P.predict((st,), 0.0, 0.1, 10)
    for k in (0, 9):
        b = boxes_of(occ, k, 0)[0]
        assert b == pytest.approx([48.0 - M, 52.0 + M, -0.5 - M, 1.5 + M], abs=1e-6)


@pytest.mark.parametrize("lon,lat", [(0.4, 0.2), (0.0, 0.3)])
def test_tracking_margins_grow_every_box_along_s_and_d(straight, lon, lat):
    """prediction.tracking_margin_lon / _lat: each box grows by exactly these along s and across d."""
    m, _ = straight
    ref = CurvilinearFrame(m.lanes["right"].centerline, band=25.0)
    P = Predictor(m, ref, PredictionParams(tracking_margin_lon=lon, tracking_margin_lat=lat))
    base = Predictor(m, ref, PredictionParams())
    obs = (Obstacle(3, ObjClass.STATIC, 0.0, 50.0, 0.5, 0.0, 0.0, 4.0, 2.0),
           Obstacle(4, ObjClass.PEDESTRIAN, 0.0, 60.0, -3.0, math.pi / 2, 1.5, 0.5, 0.5),
           Obstacle(5, ObjClass.CAR, 0.0, 20.0, 0.0, 0.0, 10.0, 4.5, 2.0))
    a, b = P.predict(obs, 0.0, 0.1, 20), base.predict(obs, 0.0, 0.1, 20)
    assert a.s_lo.shape == b.s_lo.shape and len(set(a.obs.tolist())) == 3
    assert np.allclose(b.s_lo - a.s_lo, lon) and np.allclose(a.s_hi - b.s_hi, lon)
    assert np.allclose(b.d_lo - a.d_lo, lat) and np.allclose(a.d_hi - b.d_hi, lat)
    assert np.allclose(b.s_stop - a.s_stop, lon)


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_tracking_margins_are_validated(bad):
    for name in ("tracking_margin_lon", "tracking_margin_lat"):
        with pytest.raises(ParameterError):
            PredictionParams(**{name: bad}).validate()


def test_pedestrian_disc_hand_bounds(straight):
    _, P = straight
    ped = Obstacle(4, ObjClass.PEDESTRIAN, 0.0, 60.0, -3.0, math.pi / 2, 1.5, 0.5, 0.5)
    occ = P.predict((ped,), 0.0, 0.1, 30)
    b = boxes_of(occ, 19, 0)[0]     # t in [1.9, 2.0]
    # M1: centre moves +y: d from -3 + 1.5*1.9 to -3 + 1.5*2.0, disc 0.3*4 = 1.2, body 0.4
    # speed cap: |Δ| <= 3.7917 (1.5 m/s accelerating at 0.6 to 2 m/s) + body
    assert b[3] == pytest.approx(min(-3 + 3.0 + 1.2 + 0.4, -3 + 3.7917 + 0.4) + M, abs=1e-3)
    assert b[2] == pytest.approx(-3 + 2.85 - 1.2 - 0.4 - M, abs=1e-3)
    assert b[0] == pytest.approx(60 - 1.2 - 0.4 - M, abs=1e-3) and b[1] == pytest.approx(60 + 1.6 + M, abs=1e-3)


def test_rows_of_vehicles_changing_into_the_ego_lane_are_marked_cut_in(straight):
    """A vehicle in the left lane: its possible positions in the ego's (right) lane are cut-in rows (rule 2
    decides where it may be); its own lane's are not. A vehicle behind the ego in its lane: its own rows are
    cut-in rows too (ahead of the ego only by overtaking and changing back); a leader's are not."""
    from verifier.prediction import EgoLanes

    _, P = straight
    beside = Obstacle(5, ObjClass.CAR, 0.0, 50.0, 3.5, 0.0, 10.0, 4.5, 2.0)
    behind = Obstacle(6, ObjClass.CAR, 0.0, 30.0, 0.0, 0.0, 14.0, 4.5, 2.0)
    leader = Obstacle(7, ObjClass.CAR, 0.0, 80.0, 0.0, 0.0, 8.0, 4.5, 2.0)
    ego = EgoLanes(frozenset({"right"}), 44.0, 49.0)
    occ = P.predict((beside, behind, leader), 0.0, 0.1, 30, ego=ego)
    rows = occ.interval(29, 30)
    right = occ.d_hi[rows] < 2.0
    obs = occ.obs[rows]
    cut = occ.cut_in[rows]
    assert cut[right & (obs == 0)].all() and not cut[~right & (obs == 0)].any()
    assert (obs == 0)[right].any()
    assert cut[right & (obs == 1)].all() and (right & (obs == 1)).any()
    assert not cut[obs == 2].any() and (obs == 2).any()
    unmarked = P.predict((beside, behind, leader), 0.0, 0.1, 30)
    assert not unmarked.cut_in.any()


def test_a_vehicle_ahead_in_a_lane_the_ego_straddles_is_its_leader(straight):
    """The ego across the lane line: a vehicle ahead in the left lane leads it, so its positions in the ego's
    route lane are not cut-in rows (it may move into them: the ego is behind it); one behind still is."""
    from verifier.prediction import EgoLanes

    _, P = straight
    corners_x, corners_y = np.array([44.0, 44.0, 49.0, 49.0]), np.array([0.8, 2.7, 0.8, 2.7])
    occupied = P.lanes_touched(corners_x, corners_y, 0.0)
    assert occupied == {"right", "left"}
    assert P.lanes_touched(corners_x, corners_y - 1.5, 0.0) == {"right"}
    ahead = Obstacle(5, ObjClass.CAR, 0.0, 60.0, 3.5, 0.0, 2.0, 4.5, 2.0)
    behind = Obstacle(6, ObjClass.CAR, 0.0, 30.0, 3.5, 0.0, 16.0, 4.5, 2.0)
    lanes = dict(lanes=frozenset({"right"}), rear=44.0, front=49.0)
    straddling = P.predict((ahead, behind), 0.0, 0.1, 30, ego=EgoLanes(**lanes, occupied=occupied))
    inside = P.predict((ahead, behind), 0.0, 0.1, 30, ego=EgoLanes(**lanes, occupied=frozenset({"right"})))
    for occ, ahead_cut in ((straddling, False), (inside, True)):
        right = occ.d_hi < 2.0
        assert (right & (occ.obs == 0)).any() and (right & (occ.obs == 1)).any()
        marked = occ.cut_in[right & (occ.obs == 0)]
        assert marked.all() if ahead_cut else not marked.any()
        assert occ.cut_in[right & (occ.obs == 1)].all()


def test_obstacle_far_off_the_band_that_could_reach_the_road(straight):
    _, P = straight
    far_ped = Obstacle(6, ObjClass.PEDESTRIAN, 0.0, 100.0, 60.0, 0.0, 1.0, 0.5, 0.5)   # cannot reach: ignored
    assert len(P.predict((far_ped,), 0.0, 0.1, 50)) == 0
    fast_unknown = Obstacle(7, ObjClass.UNKNOWN, 0.0, 100.0, 40.0, -1.5, 20.0, 4.0, 2.0)
    with pytest.raises(InputError, match="outside the verification band"):
        P.predict((fast_unknown,), 0.0, 0.1, 50)


def test_a_vehicle_over_the_lane_line_is_in_both_lanes(straight):
    """A slower car beside the ego's front, centred in the left lane but 0.65 m over the line into the ego's
    lane and drifting further: that part is occupied from now on (it is in the ego's lane already; rule 2
    does not gate it). Judged independently: the verified motion keeps clear of the car's true motion
    (it verified a trajectory through the car 0.5 s ahead when the car counted only in its centre's lane)."""
    from shapely import Polygon

    from verifier import Scene, Verifier
    from tests.scenes import ego_from, lane_trajectory

    m, _ = straight
    y0, yaw = 2.05, -0.04
    over = Obstacle(8, ObjClass.CAR, 0.0, 56.0, y0, yaw, 5.0, 4.5, 1.9)
    intended = lane_trajectory(m.lanes["right"], 50.0, 10.0, 0.0)
    verifier = Verifier(m)
    verdict = verifier.verify(Scene(ego_from(intended), (over,), intended))
    if not verdict.verified:
        return
    tr, vp = verdict.trajectory, verifier.params.vehicle
    back, front, hw = -vp.rear_overhang, vp.length - vp.rear_overhang, vp.width / 2
    box = lambda x, y, h, pts: Polygon([(x + math.cos(h) * u - math.sin(h) * w, y + math.sin(h) * u + math.cos(h) * w)
                                        for u, w in pts])                                   # noqa: E731
    for t, x, y, h in zip(tr.times, tr.x, tr.y, tr.yaw):
        ego = box(x, y, h, ((back, -hw), (front, -hw), (front, hw), (back, hw)))
        car = box(over.x + over.v * math.cos(yaw) * t, y0 + over.v * math.sin(yaw) * t, yaw,
                  ((-2.25, -0.95), (2.25, -0.95), (2.25, 0.95), (-2.25, 0.95)))
        assert not ego.intersects(car), f"the verified motion meets the car at t = {t:.1f} s"


def _lanes_drawn_apart(gap: float):
    """Two straight lanes 3.5 m wide along +x whose edges are ``gap`` apart (as recorded maps draw them)."""
    from verifier.road import parse_road_map

    line = lambda y: [[float(x), y] for x in range(0, 401, 4)]          # noqa: E731
    return parse_road_map({"format": "fsgw-road-map", "version": 1, "name": "apart", "lanes": [
        {"id": "right", "centerline": line(0.0), "width": 3.5, "speed_limit": 30.0, "left": "left"},
        {"id": "left", "centerline": line(3.5 + gap), "width": 3.5, "speed_limit": 30.0, "right": "right"}]})


@pytest.mark.parametrize("tolerance, lane_bound", [(0.3, True), (0.0, False)])
def test_a_car_on_the_line_between_lanes_drawn_apart_follows_them(tolerance, lane_bound):
    """A car centred in the 6 cm gap between two lanes is in traffic: its boxes stay in the two lanes (with
    no tolerance it is off every lane, M1 only, and its box spreads across the whole road and beyond)."""
    m = _lanes_drawn_apart(0.06)
    P = Predictor(m, CurvilinearFrame(m.lanes["right"].centerline, band=25.0),
                  PredictionParams(lane_edge_tolerance=tolerance))
    car = Obstacle(1, ObjClass.CAR, 0.0, 100.0, 1.78, 0.0, 20.0, 4.5, 1.9)
    b = boxes_of(P.predict((car,), 0.0, 0.1, 30), 29, 0)
    inside = b[:, 2].min() >= -1.75 - 3 * M and b[:, 3].max() <= 3.56 + 1.75 + 3 * M
    assert inside == lane_bound


def test_a_car_beyond_the_tolerance_off_the_road_is_not_put_on_a_lane():
    m = _lanes_drawn_apart(0.06)
    P = Predictor(m, CurvilinearFrame(m.lanes["right"].centerline, band=25.0), PredictionParams())
    car = Obstacle(1, ObjClass.CAR, 0.0, 100.0, -1.75 - 0.5, 0.0, 20.0, 4.5, 1.9)    # 0.5 m past the edge
    b = boxes_of(P.predict((car,), 0.0, 0.1, 30), 29, 0)
    assert b[:, 2].min() < -1.75 - 1.0
