"""Traffic agents with TRUE motion: scripted, car-following (IDM), and adversarial agents that stay
inside the prediction's assumptions (leader braking at a_max, legal cut-in, crossing pedestrian, static
obstacle). Whether they keep the verifier's assumptions is judged by hil_sim.contract from their motion."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from verifier import RoadMap

from .recording import Track

A_MAX = 8.0            # the prediction's |a| bound for vehicles (PredictionParams.vehicle.a_max)
SPEEDING = 0.2
PED_A, PED_V = 0.6, 2.0


@dataclass
class Agent:
    """Base: a box moving in the plane. Subclasses set the motion in ``step``."""

    obj_id: int
    cls: int                     # ObjClass value of the CAN contract
    x: float
    y: float
    yaw: float
    v: float
    length: float = 4.5
    width: float = 1.9
    a: float = 0.0

    def step(self, dt: float, t: float, world: "World") -> None:
        raise NotImplementedError

    def present_at(self, t: float) -> bool:
        return True

    def signals(self) -> dict:
        return {"ObjId": self.obj_id, "ObjClass": self.cls, "PosX": self.x, "PosY": self.y, "Yaw": self.yaw,
                "Speed": self.v, "LonAccel": max(-20.0, min(20.0, self.a)), "Length": self.length,
                "Width": self.width}


@dataclass
class LaneAgent(Agent):
    """A vehicle following a lane (arc length ``s``) at lateral offset ``d`` (changing lanes moves d)."""

    lane: str = ""
    s: float = 0.0
    d: float = 0.0
    speed_limit: float = 13.9

    def place(self, world: "World") -> None:
        f = world.road.lanes[self.lane].frame
        x, y = f.to_cartesian(self.s, self.d)
        self.x, self.y = float(x), float(y)
        self.yaw = float(f.heading_at(self.s)) + self._dyaw

    _dyaw: float = 0.0

    def advance(self, dt: float, accel: float, world: "World") -> None:
        accel = float(accel)
        v_new = max(self.v + accel * dt, 0.0)
        self.a = (v_new - self.v) / dt
        self.s += 0.5 * (self.v + v_new) * dt
        self.v = v_new
        ln = world.road.lanes[self.lane]
        if self.s > ln.length and ln.successors:
            self.s -= ln.length
            self.lane = ln.successors[0]
        self.s = min(self.s, world.road.lanes[self.lane].length)
        self.place(world)


@dataclass
class Scripted(LaneAgent):
    """Piecewise-constant acceleration profile: list of (t_start, accel)."""

    profile: list = field(default_factory=list)

    def step(self, dt, t, world):
        acc = 0.0
        for t0, a in self.profile:
            if t >= t0:
                acc = a
        self.advance(dt, acc, world)


@dataclass
class IDMAgent(LaneAgent):
    """Car-following (IDM) behind the nearest agent ahead in its lane (and the ego)."""

    v_des: float = 13.0
    headway: float = 1.5

    def step(self, dt, t, world):
        gap, lead_v = world.gap_ahead(self)
        a = 1.5 * (1 - (self.v / max(self.v_des, 0.1)) ** 4)
        if gap is not None:
            s_star = 2.0 + self.v * self.headway + self.v * (self.v - lead_v) / (2 * math.sqrt(1.5 * 3.0))
            a -= 1.5 * (max(s_star, 0.0) / max(gap, 0.1)) ** 2
        self.advance(dt, float(np.clip(a, -A_MAX, 2.0)), world)


@dataclass
class CutIn(LaneAgent):
    """Drives in its lane, then changes into ``target`` lane at ``t_start`` over ``duration`` seconds,
    optionally braking (a legal manoeuvre: |a| <= a_max, within the speed limit)."""

    target: str = ""
    t_start: float = 1.0
    duration: float = 2.0
    brake: float = 0.0
    _from_d: float | None = None

    def step(self, dt, t, world):
        if self.target and t >= self.t_start:
            u = self._lane_change(dt, t, world)
            self.advance(dt, -abs(self.brake) if u < 1.0 else 0.0, world)
        else:
            self.advance(dt, 0.0, world)

    def _lane_change(self, dt, t, world) -> float:
        """Moves the offset towards the target lane's centre (a cosine blend over ``duration``); returns
        the share of the change done."""
        if self._from_d is None:
            tgt = world.road.lanes[self.target].frame
            s_t, d_t, _ = tgt.to_curvilinear(self.x, self.y)
            self.lane, self.s, self._from_d = self.target, float(s_t[0]), float(d_t[0])
            self.d = self._from_d
        u = min(1.0, (t - self.t_start) / self.duration)
        d_new = self._from_d * (0.5 + 0.5 * math.cos(math.pi * u))
        self._dyaw = math.atan2(d_new - self.d, max(self.v * dt, 1e-3)) if self.v > 0.1 else 0.0
        self.d = d_new
        return u


@dataclass
class OvertakingCutIn(CutIn):
    """Overtakes the ego in its own lane at ``v`` (accelerating at ``accel`` to ``v_des``), changes into
    ``target`` once its rear is ``gap`` metres ahead of the ego's front (over ``duration`` s), then brakes at
    ``brake`` until it stands. A gap below rule 2's safe distance makes the cut-in illegal."""

    gap: float = 10.0
    v_des: float = 20.0
    accel: float = 1.0
    ego_front: float = 3.75          # the ego's reference point (rear axle) to its front bumper

    def step(self, dt, t, world):
        if self._from_d is None and self._ahead_of_ego(world) >= self.gap:
            self.t_start = t
        if self._from_d is not None or t >= self.t_start:
            u = self._lane_change(dt, t, world)
            self.advance(dt, -abs(self.brake) if u >= 1.0 else 0.0, world)
            return
        self.advance(dt, self.accel if self.v < self.v_des else 0.0, world)

    def _ahead_of_ego(self, world) -> float:
        ex, ey, _, _ = world.ego_state
        f = world.road.lanes[self.lane].frame
        s_e, _, ok = f.to_curvilinear(ex, ey)
        return (self.s - 0.5 * self.length) - (float(s_e[0]) + self.ego_front) if ok[0] else -math.inf


@dataclass
class LeaderBrake(LaneAgent):
    """Cruises, then brakes at ``decel`` (default a_max) from ``t_brake`` until standstill."""

    t_brake: float = 2.0
    decel: float = A_MAX

    def step(self, dt, t, world):
        self.advance(dt, -abs(self.decel) if t >= self.t_brake else 0.0, world)


@dataclass
class Pedestrian(Agent):
    """Walks along its heading at ``v`` from ``t_start`` (up to 2 m/s within the assumptions)."""

    t_start: float = 0.0
    walk_speed: float = 1.5

    def step(self, dt, t, world):
        target = self.walk_speed if t >= self.t_start else 0.0
        acc = float(np.clip((target - self.v) / dt, -PED_A, PED_A))
        self.v = max(0.0, self.v + acc * dt)
        self.a = acc
        self.x += self.v * math.cos(self.yaw) * dt
        self.y += self.v * math.sin(self.yaw) * dt


@dataclass
class Static(Agent):
    """A static obstacle; with ``appear_at`` it is only there (and sensed) from that time on."""

    appear_at: float = 0.0

    def step(self, dt, t, world):
        self.v = 0.0

    def present_at(self, t: float) -> bool:
        return t >= self.appear_at


@dataclass
class Replayed(Agent):
    """A recorded road user: its recorded motion from ``t_offset`` (recording time at simulation time 0),
    present while its record covers the time."""

    track: Track | None = None
    t_offset: float = 0.0

    def __post_init__(self) -> None:
        self._set(0.0)

    def _set(self, t: float) -> None:
        self.x, self.y, self.yaw, self.v, self.a = self.track.state(t + self.t_offset)

    def step(self, dt, t, world):
        self._set(t + dt)

    def present_at(self, t: float) -> bool:
        return self.track.covers(t + self.t_offset)


@dataclass
class World:
    road: RoadMap
    agents: list
    t: float = 0.0
    ego_state: tuple = (0.0, 0.0, 0.0, 0.0)     # x, y, yaw, v (for IDM agents that follow the ego)

    def present(self) -> list:
        return [a for a in self.agents if a.present_at(self.t)]

    def gap_ahead(self, me: LaneAgent):
        f = self.road.lanes[me.lane].frame
        best = None
        pts = [(a.x, a.y, a.v, a.length) for a in self.present() if a is not me]
        ex, ey, _, ev = self.ego_state
        pts.append((ex, ey, ev, 4.5))
        for x, y, v, length in pts:
            s, d, ok = f.to_curvilinear(x, y)
            if ok[0] and abs(d[0] - me.d) < 2.0 and s[0] > me.s:
                gap = s[0] - me.s - 0.5 * (length + me.length)
                if best is None or gap < best[0]:
                    best = (gap, v)
        return best if best is not None else (None, 0.0)

    def step(self, dt: float) -> None:
        for a in self.agents:
            a.step(dt, self.t, self)
        self.t += dt
