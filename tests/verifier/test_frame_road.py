"""Curvilinear frame and road map format."""

import copy
import json
import math

import numpy as np
import pytest

from verifier import CurvilinearFrame, FrameError, RoadMapError, load_road_map, parse_road_map, sample_map_path


def circle(R=100.0, angle=1.5, n=200):
    th = np.linspace(0, angle, n)
    return np.c_[R * np.sin(th), R - R * np.cos(th)]


def test_straight_frame_is_exact():
    f = CurvilinearFrame(np.array([[0.0, 0.0], [100.0, 0.0]]))
    s, d, ok = f.to_curvilinear([10.0, 55.5], [2.0, -3.0])
    assert ok.all()
    assert np.allclose(s, [10.0, 55.5]) and np.allclose(d, [2.0, -3.0])
    assert f.heading_at(30.0) == pytest.approx(0.0)
    assert f.curvature_at(30.0) == pytest.approx(0.0)


def test_curved_frame_against_the_circle():
    R = 100.0
    f = CurvilinearFrame(circle(R))
    rng = np.random.default_rng(0)
    s = rng.uniform(1, f.length - 1, 500)
    d = rng.uniform(-10, 10, 500)
    x, y = f.to_cartesian(s, d)
    s2, d2, ok = f.to_curvilinear(x, y)
    assert ok.all()
    assert np.max(np.abs(s2 - s)) < 1e-9 and np.max(np.abs(d2 - d)) < 1e-9      # exact round trip
    # d is the distance to the circle (left of a left turn = towards the centre), up to the chord error
    assert np.max(np.abs((R - np.hypot(x, y - R)) - d)) < 2e-3
    assert f.curvature_at(f.length / 2) == pytest.approx(1 / R, rel=1e-3)
    assert f.heading_at(0.0) == pytest.approx(0.0, abs=1e-2)


def test_frame_is_continuous_across_joints():
    # a polyline with a sharp-ish corner (20 degrees): points moved across the joint move s continuously
    f = CurvilinearFrame(np.array([[0.0, 0.0], [50.0, 0.0], [50 + 50 * math.cos(0.35), 50 * math.sin(0.35)]]),
                         max_spacing=100.0)
    for d in (-3.0, 0.0, 3.0):
        ss = np.linspace(45, 55, 201)
        x, y = f.to_cartesian(ss, np.full_like(ss, d))
        s2, d2, ok = f.to_curvilinear(x, y)
        assert ok.all()
        assert np.all(np.diff(s2) > 0)
        assert np.max(np.abs(np.diff(s2))) < 0.2      # no jump (step is 0.05 in s)
        assert np.allclose(d2, d, atol=1e-9)
        h = f.heading_at(ss)
        assert np.max(np.abs(np.diff(h))) < 0.01       # heading continuous too


def test_points_far_off_the_path_are_an_error():
    f = CurvilinearFrame(np.array([[0.0, 0.0], [100.0, 0.0]]), band=20.0)
    s, d, ok = f.to_curvilinear([50.0, 50.0, -30.0], [19.0, 40.0, 0.0])
    assert ok.tolist() == [True, False, False]
    assert np.isnan(s[1]) and np.isnan(d[2])
    with pytest.raises(FrameError, match="off the reference path"):
        f.project(50.0, 40.0)


def test_sample_maps_load():
    for name in ("straight_2lane_shoulder", "curved_3lane", "urban_crossing"):
        m = load_road_map(sample_map_path(name))
        assert len(m.lanes) >= 3
    m = load_road_map(sample_map_path("straight_2lane_shoulder"))
    assert sorted(m.same_direction_neighbours("right")) == ["left", "shoulder"]
    assert m.lanes["shoulder"].kind == "shoulder"
    c = load_road_map(sample_map_path("curved_3lane"))
    assert c.lanes["lane0"].frame.curvature_at(150.0) == pytest.approx(1 / 150, rel=0.05)
    u = load_road_map(sample_map_path("urban_crossing"))
    assert u.chains_from("east_in", 150) == [("east_in", "east_mid", "east_out")]
    assert u.same_direction_neighbours("east_in") == []          # the neighbour is oncoming traffic
    assert {h[0] for h in u.locate(100.0, -1.75)} >= {"east_mid", "north", "south"}


def _doc():
    return json.loads(sample_map_path("straight_2lane_shoulder").read_text())


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="other"), "format"),
    (lambda d: d.update(version=2), "version"),
    (lambda d: d.update(lanes=[]), "lanes"),
    (lambda d: d["lanes"][0].update(width=-1), "width"),
    (lambda d: d["lanes"][0].update(width=float("nan")), "width"),
    (lambda d: d["lanes"][0].update(speed_limit="fast"), "speed_limit"),
    (lambda d: d["lanes"][0].update(left="nowhere"), "unknown lane 'nowhere'"),
    (lambda d: d["lanes"][0].update(kind="bus"), "kind"),
    (lambda d: d["lanes"][0].update(centerline=[[0, 0]]), "centerline"),
    (lambda d: d["lanes"][0].update(centerline=[[0, 0], [0, 0], [1, 1]]), "closer than 1 mm"),
    (lambda d: d["lanes"][0]["centerline"].__setitem__(3, [1, float("inf")]), "centerline"),
    (lambda d: d["lanes"][1].update(id=d["lanes"][0]["id"]), "duplicate"),
    (lambda d: d["lanes"][0].update(successors=["left"]), "successors"),
    (lambda d: d["lanes"][0].update(colour="red"), "unknown key"),
])
def test_bad_maps_are_rejected_with_the_key_named(mutate, message):
    doc = copy.deepcopy(_doc())
    mutate(doc)
    with pytest.raises(RoadMapError, match=message):
        parse_road_map(doc)


def test_bad_map_files(tmp_path):
    p = tmp_path / "m.json"
    p.write_text("{not json")
    with pytest.raises(RoadMapError, match="invalid JSON at line 1"):
        load_road_map(p)
    with pytest.raises(RoadMapError, match="cannot read"):
        load_road_map(tmp_path / "missing.json")
    p.write_bytes(b"\xff\xfe")
    with pytest.raises(RoadMapError, match="UTF-8"):
        load_road_map(p)


@pytest.mark.parametrize("name", ["curved_3lane", "urban_crossing", "straight_2lane_shoulder"])
def test_frame_set_projects_like_each_frame(name):
    """FrameSet (every lane at once, far lanes skipped by their bounding boxes) gives exactly what each
    lane's own frame gives, valid or not; lazily built hashes give the same as built ones."""
    from verifier.frame import FrameSet
    m = load_road_map(sample_map_path(name))
    frames = [lane.frame for lane in m.lanes.values()]
    fs = FrameSet(frames)
    rng = np.random.default_rng(1)
    x0, y0, x1, y1 = m.bounds(60.0)
    x = rng.uniform(x0, x1, 400)
    y = rng.uniform(y0, y1, 400)
    s_all, d_all, active = fs.project(x, y)
    valid_somewhere = 0
    for j, f in enumerate(frames):
        s, d, ok = f.to_curvilinear(x, y)
        np.testing.assert_array_equal(s_all[j], s)
        np.testing.assert_array_equal(d_all[j], d)
        if ok.any():
            assert j in active
            valid_somewhere += 1
    assert valid_somewhere == len(frames)
    # a frame built fresh (its hash not built yet) projects the same
    g = CurvilinearFrame(frames[0].points, band=frames[0].band)
    np.testing.assert_array_equal(g.to_curvilinear(x, y)[0], frames[0].to_curvilinear(x, y)[0])
    # the bounding-box test never rules out a point the frame accepts
    for f in frames:
        s, _, ok = f.to_curvilinear(x, y)
        for xi, yi in zip(x[ok], y[ok]):
            assert f.may_contain((xi, yi, xi, yi))
