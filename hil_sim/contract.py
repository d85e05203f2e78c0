"""The simulator's traffic judged against the verifier's contract (verifier.assumptions), from its TRUE
motion: every rule a road user breaks is recorded with the time, so that a collision can be classified
as the ego's or the other's (with the rule it broke)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from verifier import Params, RoadMap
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
    breaches: list[Breach] = field(default_factory=list)
    _in_ego_lane: dict = field(default_factory=dict)
    _start: dict = field(default_factory=dict)
    _ego_lane: str | None = None

    def broken(self, obj_id: int, until: float = math.inf) -> list[Breach]:
        return [b for b in self.breaches if b.obj_id == obj_id and b.t <= until]

    def cut_ins(self) -> list[Breach]:
        """The illegal cut-ins seen."""
        return [b for b in self.breaches if b.rule == Rule.CUT_IN]

    def observe(self, t: float, ego, agents) -> None:
        ego_lane = self._lane_of(ego.x, ego.y, ego.yaw)
        lane_id = ego_lane.id if ego_lane is not None else None
        if lane_id != self._ego_lane:         # the ego changed lanes: who is in its new lane did not cut in
            self._ego_lane = lane_id
            self._in_ego_lane.clear()
        for a in agents:
            if a.cls in VEHICLES:
                self._vehicle(t, a, ego, ego_lane)
            elif a.cls == PEDESTRIAN:
                self._pedestrian(t, a)
            elif a.cls == STATIC:
                self._static(t, a)

    # ------------------------------------------------------------------ per class
    def _note(self, t: float, a, rule: Rule, detail: str) -> None:
        if not any(b.obj_id == a.obj_id and b.rule == rule for b in self.breaches):   # the first of each
            self.breaches.append(Breach(t, a.obj_id, rule, detail))

    def _vehicle(self, t: float, a, ego, ego_lane) -> None:
        lim = limits_for(self.params.prediction, a.cls == BICYCLE)
        if not acceleration_ok(a.a, a.v, lim, 1e-3):
            self._note(t, a, Rule.ACCELERATION, f"|a| = {abs(a.a):.2f} m/s^2")
        lane = self._lane_of(a.x, a.y, a.yaw)
        if lane is not None and not speed_ok(a.v, lane.speed_limit, lim, 1e-3):
            self._note(t, a, Rule.SPEED, f"{a.v:.2f} m/s on a {lane.speed_limit:.1f} m/s lane")
        if lane is not None and lane.kind == "shoulder" and not self.params.prediction.others_use_shoulder:
            self._note(t, a, Rule.NO_SHOULDER, f"on {lane.id}")
        self._cut_in(t, a, ego, ego_lane)

    def _cut_in(self, t: float, a, ego, lane) -> None:
        """Rule CUT_IN at the moment the vehicle's footprint first reaches the ego's lane."""
        inside = lane is not None and self._touches(lane, a)
        was = self._in_ego_lane.get(a.obj_id)
        self._in_ego_lane[a.obj_id] = inside
        if not inside or was is None or was:  # not in it, first seen there (leader or follower), or stayed
            return
        f = lane.frame
        s_corners = [f.to_curvilinear(x, y)[0][0] for x, y in _corners(a)]
        s_ego, _, ok = f.to_curvilinear(ego.x, ego.y)
        if not ok[0]:
            return
        ego_front = s_ego[0] + self.ego_length - self.ego_rear_overhang
        ego_rear = s_ego[0] - self.ego_rear_overhang
        gap = min(s_corners) - ego_front
        behind = max(s_corners) < ego_rear
        if not cut_in_legal(gap, behind, ego.v, a.v, self.params):
            need = safe_cut_in_gap(ego.v, a.v, self.params)
            self._note(t, a, Rule.CUT_IN, f"entered the ego's lane {gap:.2f} m ahead of its front "
                                          f"(needed {need:.2f} m at {ego.v:.1f} / {a.v:.1f} m/s)")

    def _pedestrian(self, t: float, a) -> None:
        pp = self.params.prediction
        if abs(a.v) > pp.pedestrian_v_max + 1e-3:
            self._note(t, a, Rule.PEDESTRIAN_SPEED, f"{abs(a.v):.2f} m/s")
        if abs(a.a) > pp.pedestrian_a_max + 1e-3:
            self._note(t, a, Rule.PEDESTRIAN_ACCELERATION, f"|a| = {abs(a.a):.2f} m/s^2")

    def _static(self, t: float, a) -> None:
        start = self._start.setdefault(a.obj_id, (a.x, a.y))
        if math.hypot(a.x - start[0], a.y - start[1]) > 1e-6:
            self._note(t, a, Rule.STATIC, "moved")

    # ------------------------------------------------------------------ geometry
    def _lane_of(self, x: float, y: float, yaw: float):
        hits = self.road.locate(x, y, yaw)
        return self.road.lanes[hits[0][0]] if hits else None

    @staticmethod
    def _touches(lane, a) -> bool:
        for x, y in _corners(a):
            s, d, ok = lane.frame.to_curvilinear(x, y)
            if ok[0] and abs(d[0]) <= 0.5 * lane.width and 0.0 <= s[0] <= lane.length:
                return True
        return False


def _corners(a) -> list[tuple[float, float]]:
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    hl, hw = 0.5 * a.length, 0.5 * a.width
    return [(a.x + c * u - s * w, a.y + s * u + c * w) for u in (-hl, hl) for w in (-hw, hw)]
