"""The simulator's traffic judged against the verifier's contract (verifier.assumptions), from its TRUE
motion: every rule a road user breaks is recorded with the time, so that a collision can be classified
as the ego's or the other's (with the rule it broke)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from verifier import Params, RoadMap
from verifier.frame import FrameSet
from verifier.assumptions import Rule, acceleration_ok, cut_in_legal, limits_for, safe_cut_in_gap, speed_ok

CAR, TRUCK, MOTORCYCLE, BICYCLE, PEDESTRIAN, STATIC = 1, 2, 3, 4, 5, 6
VEHICLES = (0, CAR, TRUCK, MOTORCYCLE, BICYCLE)


@dataclass(frozen=True)
class Breach:
    t: float
    obj_id: int
    rule: Rule
    detail: str

    def __str__(self) -> str:
        return f"{self.rule.value}: {self.detail} (t = {self.t:.2f} s)"


@dataclass
class ContractMonitor:
    """Observes the ego and the agents every simulation step."""

    road: RoadMap
    params: Params
    ego_length: float = 4.5
    ego_rear_overhang: float = 0.75
    ego_width: float = 2.0
    breaches: list[Breach] = field(default_factory=list)
    _in_ego_lane: dict = field(default_factory=dict)     # (id, ego lane): in that lane at the last step
    _followers: set = field(default_factory=set)         # (id, ego lane): a follower in that lane
    _beside: dict = field(default_factory=dict)          # rule BESIDE: the least depth while held
    _start: dict = field(default_factory=dict)
    _ego_lanes: tuple = ()                               # the lanes the ego's footprint is in
    _frames: FrameSet | None = None
    _ids: list = field(default_factory=list)
    entries: list[tuple[float, int, float]] = field(default_factory=list)   # (t, id, gap): every cut-in

    def broken(self, obj_id: int, until: float = math.inf) -> list[Breach]:
        return [b for b in self.breaches if b.obj_id == obj_id and b.t <= until]

    def cut_ins(self) -> list[Breach]:
        """The illegal cut-ins seen."""
        return [b for b in self.breaches if b.rule == Rule.CUT_IN]

    def observe(self, t: float, ego, agents) -> None:
        lanes = self._lanes_of([ego] + list(agents))
        ego_lanes = self._footprint_lanes(ego, lanes[0])
        self._relane(tuple(lane.id for lane in ego_lanes))
        for a, lane in zip(agents, lanes[1:]):
            if a.cls in VEHICLES:
                self._vehicle(t, a, lane, ego, ego_lanes)
            elif a.cls == PEDESTRIAN:
                self._pedestrian(t, a)
            elif a.cls == STATIC:
                self._static(t, a)

    def _relane(self, ids: tuple) -> None:
        """The ego's lanes changed: who is in a lane new to it did not cut in; into a lane continuing one of
        its lanes (a successor lanelet) that lane's followers behind stay followers."""
        old = self._ego_lanes
        if ids == old:
            return
        self._ego_lanes = ids
        inside, followers = {}, set()
        for lid in ids:
            for was in (lid,) if lid in old else [p for p in old if self._continues(p, lid)]:
                kept = {k[0] for k in self._followers if k[1] == was}
                followers |= {(k, lid) for k in kept}
                inside.update({(k, lid): True for k in kept})
                if was == lid:
                    inside.update({k: v for k, v in self._in_ego_lane.items() if k[1] == lid})
        self._in_ego_lane, self._followers = inside, followers
        self._beside.clear()

    # ------------------------------------------------------------------ per class
    def collided(self, t: float, obj_id: int) -> None:
        """A collision of the ego with ``obj_id`` at t. A follower that touches the ego has reached it (rule
        FOLLOWER): the footprints may meet a step before their extents along the lane overlap."""
        if any(k[0] == obj_id for k in self._followers):
            self._note(t, obj_id, Rule.FOLLOWER, "ran into the ego from behind in its lane")

    def _note(self, t: float, obj_id: int, rule: Rule, detail: str) -> None:
        if not any(b.obj_id == obj_id and b.rule == rule for b in self.breaches):   # the first of each
            self.breaches.append(Breach(t, obj_id, rule, detail))

    def _vehicle(self, t: float, a, lane, ego, ego_lanes: list) -> None:
        lim = limits_for(self.params.prediction, a.cls == BICYCLE)
        if not acceleration_ok(a.a, a.v, lim, 1e-3):
            self._note(t, a.obj_id, Rule.ACCELERATION, f"|a| = {abs(a.a):.2f} m/s^2")
        if a.v < -0.1:
            self._note(t, a.obj_id, Rule.NO_REVERSING, f"{a.v:.2f} m/s")
        elif lane is not None and not speed_ok(a.v, lane.speed_limit, lim, 1e-3):
            self._note(t, a.obj_id, Rule.SPEED, f"{a.v:.2f} m/s on a {lane.speed_limit:.1f} m/s lane")
        if lane is not None and lane.kind == "shoulder" and not self.params.prediction.others_use_shoulder:
            self._note(t, a.obj_id, Rule.NO_SHOULDER, f"on {lane.id}")
        for ego_lane in ego_lanes:
            self._cut_in(t, a, ego, ego_lane, lane)
        self._held_beside(t, a, ego, ego_lanes, lane)

    def _held_beside(self, t: float, a, ego, ego_lanes: list, own) -> None:
        """Rule BESIDE: a vehicle whose centre is outside the ego's lanes, partly in one, not wholly behind the
        ego and less than rule 2's gap ahead of its front, goes no deeper into it than the least it reached
        while so."""
        place = lane = None
        if own is None or own.id not in self._ego_lanes:
            lane = next((el for el in ego_lanes if self._touches(el, a)), None)
            place = self._along(lane, a, ego) if lane is not None else None
        held = place is not None and not place[1] and place[0] < safe_cut_in_gap(ego.v, a.v, self.params)
        if not held or any(b.rule == Rule.CUT_IN for b in self.broken(a.obj_id)):   # one illegal cut-in, one breach
            self._beside.pop(a.obj_id, None)
            return
        depth = self._depth(lane, a)
        least = self._beside.setdefault(a.obj_id, depth)
        if depth > least + self.params.prediction.beside_tolerance:
            self._note(t, a.obj_id, Rule.BESIDE, f"{depth - least:.2f} m deeper into the ego's lane "
                                          f"{place[0]:.2f} m ahead of its front")
        self._beside[a.obj_id] = min(least, depth)

    def _cut_in(self, t: float, a, ego, lane, own) -> None:
        """Rule CUT_IN at the moment the vehicle's footprint first reaches one of the ego's lanes (``lane``);
        rule FOLLOWER while it is in that lane behind the ego, or in a lanelet before it (``own``: the
        vehicle's lane)."""
        key = (a.obj_id, lane.id)
        inside = self._touches(lane, a)
        if not inside and key in self._followers and self._continues(getattr(own, "id", None), lane.id):
            return
        was = self._in_ego_lane.get(key)
        self._in_ego_lane[key] = inside
        if not inside:
            self._followers.discard(key)
            return
        place = self._along(lane, a, ego)
        if place is None:
            return
        gap, behind, overlap = place
        if behind and not was:              # first seen there or entered, wholly behind: a follower
            self._followers.add(key)
        elif key in self._followers and overlap > 0.0:
            self._note(t, a.obj_id, Rule.FOLLOWER, f"reached {overlap:.2f} m past the ego's rear in its lane")
        if was is None or was:              # first seen there (a leader or follower), or stayed
            return
        if not behind:
            self.entries.append((t, a.obj_id, gap))
        if not cut_in_legal(gap, behind, ego.v, a.v, self.params):
            need = safe_cut_in_gap(ego.v, a.v, self.params)
            self._note(t, a.obj_id, Rule.CUT_IN, f"entered the ego's lane {gap:.2f} m ahead of its front "
                                          f"(needed {need:.2f} m at {ego.v:.1f} / {a.v:.1f} m/s)")

    def _along(self, lane, a, ego) -> tuple[float, bool, float] | None:
        """Along the ego's lane: the gap from the ego's front to the vehicle's rear, whether it is wholly
        behind the ego's rear, and how far its front reaches past that rear (footprints with headings)."""
        f = lane.frame
        mine = _extent(f, ego.x, ego.y, ego.yaw, self.ego_rear_overhang, self.ego_length - self.ego_rear_overhang,
                       0.5 * self.ego_width)
        theirs = _extent(f, a.x, a.y, a.yaw, 0.5 * a.length, 0.5 * a.length, 0.5 * a.width)
        if theirs is None:                     # its centre is off the lane's frame: the corners that are on it
            xy = np.array(_corners(a))
            s_c, _, valid = f.to_curvilinear(xy[:, 0], xy[:, 1])
            theirs = (float(s_c[valid].min()), float(s_c[valid].max())) if valid.any() else None
        if mine is None or theirs is None:
            return None
        (ego_rear, ego_front), (rear, front) = mine, theirs
        return rear - ego_front, front < ego_rear, front - ego_rear

    def _pedestrian(self, t: float, a) -> None:
        pp = self.params.prediction
        if abs(a.v) > pp.pedestrian_v_max + 1e-3:
            self._note(t, a.obj_id, Rule.PEDESTRIAN_SPEED, f"{abs(a.v):.2f} m/s")
        if abs(a.a) > pp.pedestrian_a_max + 1e-3:
            self._note(t, a.obj_id, Rule.PEDESTRIAN_ACCELERATION, f"|a| = {abs(a.a):.2f} m/s^2")

    def _static(self, t: float, a) -> None:
        start = self._start.setdefault(a.obj_id, (a.x, a.y))
        if math.hypot(a.x - start[0], a.y - start[1]) > 1e-6:
            self._note(t, a.obj_id, Rule.STATIC, "moved")

    # ------------------------------------------------------------------ geometry
    def _lanes_of(self, users) -> list:
        """The lane each road user's reference point is on (its direction within 90 degrees), nearest
        centreline first; None off every lane. All lanes projected in one pass."""
        if self._frames is None:
            self._ids = list(self.road.lanes)
            self._frames = FrameSet([self.road.lanes[i].frame for i in self._ids])
        x = np.array([u.x for u in users], dtype=float)
        y = np.array([u.y for u in users], dtype=float)
        yaw = np.array([u.yaw for u in users], dtype=float)
        s, d, active = self._frames.project(x, y)
        best = np.full(len(users), np.inf)
        out: list = [None] * len(users)
        for j in active.tolist():
            lane = self.road.lanes[self._ids[j]]
            heading = lane.frame.heading_at(np.nan_to_num(s[j]))
            ok = (np.isfinite(s[j]) & (np.abs(d[j]) <= 0.5 * lane.width) & (s[j] >= 0) & (s[j] <= lane.length)
                  & (np.cos(yaw - heading) >= 0.0) & (np.abs(d[j]) < best))
            for i in np.flatnonzero(ok).tolist():
                best[i], out[i] = abs(d[j][i]), lane
        return out

    def _footprint_lanes(self, ego, own) -> list:
        """The lanes the ego is in: its reference point's (``own``) first, then every other lane one of its
        footprint's corners is in (heading along it)."""
        c, s = math.cos(ego.yaw), math.sin(ego.yaw)
        hw = 0.5 * self.ego_width
        ends = (-self.ego_rear_overhang, self.ego_length - self.ego_rear_overhang)
        x = np.array([ego.x + c * u - s * w for u in ends for w in (-hw, hw)])
        y = np.array([ego.y + s * u + c * w for u in ends for w in (-hw, hw)])
        s_all, d_all, active = self._frames.project(x, y)
        out = [] if own is None else [own]
        for j in active.tolist():
            lane = self.road.lanes[self._ids[j]]
            heading = lane.frame.heading_at(np.nan_to_num(s_all[j]))
            inside = (np.isfinite(s_all[j]) & (np.abs(d_all[j]) <= 0.5 * lane.width) & (s_all[j] >= 0)
                      & (s_all[j] <= lane.length) & (np.cos(ego.yaw - heading) >= 0.0))
            if inside.any() and all(lane.id != o.id for o in out):
                out.append(lane)
        return out

    def _continues(self, before: str | None, after: str | None) -> bool:
        """Is lane ``after`` a successor of lane ``before`` (the same lane, the next lanelet)?"""
        return before is not None and after is not None and after in self.road.lanes[before].successors

    @staticmethod
    def _depth(lane, a) -> float:
        """How far its footprint's corners reach into the lane past its edge [m] (-inf: no corner beside it)."""
        out = -math.inf
        for x, y in _corners(a):
            s, d, ok = lane.frame.to_curvilinear(x, y)
            if ok[0] and 0.0 <= s[0] <= lane.length:
                out = max(out, 0.5 * lane.width - abs(float(d[0])))
        return out

    @classmethod
    def _touches(cls, lane, a) -> bool:
        return cls._depth(lane, a) >= 0.0


def _corners(a) -> list[tuple[float, float]]:
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    hl, hw = 0.5 * a.length, 0.5 * a.width
    return [(a.x + c * u - s * w, a.y + s * u + c * w) for u in (-hl, hl) for w in (-hw, hw)]


def _extent(frame, x: float, y: float, yaw: float, back: float, front: float, half_width: float):
    """The least and greatest arc length on ``frame`` of a box reaching ``back`` behind and ``front`` ahead of
    (x, y) along ``yaw``: from its reference point's position and its heading relative to the lane (so it
    holds beyond the ends of a short lane too); None if the point is off the frame."""
    s, _, ok = frame.to_curvilinear(x, y)
    if not ok[0]:
        return None
    rel = yaw - float(frame.heading_at(s[0]))
    c, w = math.cos(rel), half_width * abs(math.sin(rel))
    ends = (float(s[0]) + front * c, float(s[0]) - back * c)
    return min(ends) - w, max(ends) + w
