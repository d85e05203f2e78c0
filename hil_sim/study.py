"""The open-loop replay study on recorded traffic (the paper's Sec. VI-D): each recorded vehicle in turn is
the ego, its recorded future (up to 5 s) the intended trajectory, every ``period`` seconds, all other
recorded road users the obstacles, default parameters. The QPs' time limits are counted in the work model's
iterations (an unlimited ModelledBudget), so the verdicts do not depend on the machine's load. Per cycle:
the verdict, the same cycle with no obstacles (the ceiling), the verification's time, and for a verified
trajectory an independent check against the others' RECORDED motion (footprint polygons), each overlap
classified by the contract.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.signal import savgol_filter
from shapely import intersects, polygons

from verifier import EgoState, Params, Scene, Trajectory, Verifier
from verifier.budget import ModelledBudget

from .contract import ContractMonitor
from .recording import VEHICLE_CLASSES, Recording, Track

HORIZON = 5.0           # [s] the recorded future taken as the intended trajectory, at most ...
MIN_FUTURE = 2.0        # [s] ... and at least
DT = 0.1                # [s] its time step
SMOOTH_WINDOW = 2.1     # [s] Savitzky-Golay window over the recorded positions (measurement noise)
SLOW = 2.0              # [m/s] below this the heading is held (the positions' noise decides their direction)


@dataclass
class Cycle:
    """One verification of the study."""

    file: str
    ego_id: int
    t: float
    obstacles: int
    verified: bool
    in_full: bool
    time_to_react: float | None
    reason: str
    ceiling: bool                       # verified with no obstacles at all
    wall_ms: float
    cpu_ms: float
    checked: bool = False               # the verified trajectory was checked against the recorded motion
    overlaps: list = field(default_factory=list)    # {"obj_id", "t", "kind"}: "ego" or the rule it broke


def intended_from_track(track: Track, t: float, params: Params) -> Trajectory | None:
    """The track's future from t (up to HORIZON, at least MIN_FUTURE) as a planner would send it: the
    recorded path smoothed (Savitzky-Golay), its speed and heading taken from it, and the rear axle's
    positions integrated from them, so that every field describes one motion. The filter also sees the
    recorded positions up to half its window before t and after the end, where there are any: a fit at the
    edge of its data extrapolates the noise (accelerations of 4-7 m/s^2 at t that the recording's
    positions do not have)."""
    end = min(t + HORIZON, track.t_end)
    if end - t < MIN_FUTURE - 1e-9:
        return None
    n = int(round((end - t) / DT)) + 1
    half = int(round(0.5 * SMOOTH_WINDOW / DT))
    before = min(half, int(math.floor((t - track.t0) / DT + 1e-9)))
    after = min(half, int(math.floor((track.t_end - end) / DT + 1e-9)))
    v, yaw = _smoothed_motion(track, t - DT * before, before + n + after)
    v, yaw = v[before:before + n], yaw[before:before + n]
    x0, y0 = track.state(t)[:2]
    ds = 0.5 * (v[1:] + v[:-1]) * DT
    mid = 0.5 * (yaw[1:] + yaw[:-1])
    c = params.vehicle.center_offset
    x = x0 - c * math.cos(yaw[0]) + np.r_[0.0, np.cumsum(ds * np.cos(mid))]
    y = y0 - c * math.sin(yaw[0]) + np.r_[0.0, np.cumsum(ds * np.sin(mid))]
    a = np.r_[np.diff(v) / DT, 0.0]
    a[-1] = a[-2] if n > 1 else 0.0
    kappa = np.r_[np.diff(yaw) / np.maximum(ds, 1e-3), 0.0]
    kappa[-1] = kappa[-2] if n > 1 else 0.0
    return Trajectory(t0=float(t), dt=DT, x=x, y=y, yaw=yaw, v=v, a=a, kappa=kappa)


def _smoothed_motion(track: Track, start: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Speed and heading of the track's n positions DT apart from ``start``, smoothed (Savitzky-Golay)."""
    centre = np.array([track.state(start + DT * i)[:2] for i in range(n)])
    win = min(int(round(SMOOTH_WINDOW / DT)) | 1, n if n % 2 else n - 1)
    vel = (savgol_filter(centre, win, 3, deriv=1, delta=DT, axis=0, mode="interp") if win >= 5
           else np.gradient(centre, DT, axis=0))
    v = np.hypot(vel[:, 0], vel[:, 1])
    moving = v > SLOW           # slower, the recorded positions' noise is all their direction says
    last = np.maximum.accumulate(np.where(moving, np.arange(n), -1))     # slow: the last heading it had
    yaw = np.unwrap(np.where(last < 0, track.state(start)[2], np.arctan2(vel[:, 1], vel[:, 0])[np.maximum(last, 0)]))
    if win >= 5:                      # speed and heading smoothed once more: their rates are the fields
        v = np.maximum(savgol_filter(v, win, 2, mode="interp"), 0.0)
        yaw = savgol_filter(yaw, win, 2, mode="interp")
    return v, yaw


def study_recording(rec: Recording, params: Params | None = None, period: float = 0.5,
                    progress=None, egos: int | None = None) -> list[Cycle]:
    """Every (vehicle, time) cycle of one recording (of its first ``egos`` vehicles if given)."""
    params = params or Params()
    verifier = Verifier(rec.road, params)
    verifier.prepare()
    empty = Verifier(rec.road, params)
    out = []
    for track, t in study_times(rec, period, egos):
        cycle = _cycle(rec, track, t, params, verifier, empty)
        if cycle is not None:
            out.append(cycle)
        if progress is not None:
            progress()
    return out


def study_times(rec: Recording, period: float, egos: int | None = None):
    """The study's (vehicle, time) pairs: every ``period`` seconds of each recorded vehicle's track (of the
    first ``egos`` vehicles if given) up to MIN_FUTURE before its end."""
    for track in [tr for tr in rec.tracks if tr.obj_class in VEHICLE_CLASSES][:egos]:
        t = math.ceil(track.t0 / period - 1e-9) * period
        while t <= track.t_end - MIN_FUTURE + 1e-9:
            yield track, t
            t += period


def recorded_scene(rec: Recording, track: Track, t: float, params: Params) -> Scene | None:
    """The scene of one study cycle: the track's recorded future as the intended trajectory, the ego state
    its start, every other recorded road user an obstacle; None when too little future is recorded."""
    intended = intended_from_track(track, t, params)
    if intended is None:
        return None
    ego = EgoState(t=t, x=float(intended.x[0]), y=float(intended.y[0]), yaw=float(intended.yaw[0]),
                   v=float(intended.v[0]), a=float(intended.a[0]), kappa=float(intended.kappa[0]))
    return Scene(ego, rec.obstacles_at(t, without=track.obj_id), intended)


def _cycle(rec, track, t, params, verifier, empty) -> Cycle | None:
    scene = recorded_scene(rec, track, t, params)
    if scene is None:
        return None
    w0, c0 = time.perf_counter(), time.process_time()
    verdict = verifier.verify(scene, budget=ModelledBudget(math.inf))
    wall, cpu = (time.perf_counter() - w0) * 1e3, (time.process_time() - c0) * 1e3
    ceiling = empty.verify(Scene(scene.ego, (), scene.intended), budget=ModelledBudget(math.inf)).verified
    cycle = Cycle(file=rec.name, ego_id=track.obj_id, t=round(t, 3), obstacles=len(scene.obstacles),
                  verified=verdict.verified, in_full=verdict.verified and verdict.reason == "verified",
                  time_to_react=verdict.time_to_react if verdict.verified else None,
                  reason=reason_key(verdict.reason), ceiling=ceiling, wall_ms=round(wall, 3), cpu_ms=round(cpu, 3))
    if verdict.verified:
        cycle.checked = True
        cycle.overlaps = recorded_overlaps(rec, track.obj_id, verdict.trajectory, params)
    return cycle


def reason_key(reason: str) -> str:
    """The kind of a verdict's reason, without its numbers: for a search that found no fail-safe, why
    braking failed (else the first manoeuvre's reason), notes about fallbacks left out."""
    if reason.startswith("no fail-safe") and "): " in reason:
        parts = [p.strip() for p in reason.split("): ", 1)[1].split(";")]
        notes = {i - 1 for i, p in enumerate(parts) if p.startswith("using")}       # "...; using a fallback"
        failures = [p for i, p in enumerate(parts) if p and i not in notes and not p.startswith("using")]
        brake = [p for p in failures if p.startswith("brake:")]
        reason = (brake or failures or parts)[0]
    return re.sub(r"-?\d+(\.\d+)?", "#", reason)[:100]


# ----------------------------------------------------------------------------- the independent check
def _footprint(x, y, yaw, length, width, back):
    """Rectangles (m polygons) of boxes ``length`` x ``width`` whose reference point is ``back`` behind the
    front-to-rear axis origin (all per box or scalars)."""
    x, y, yaw = (np.atleast_1d(np.asarray(q, dtype=float)) for q in (x, y, yaw))
    m = x.shape[0]
    length, width, back = (np.broadcast_to(np.asarray(q, dtype=float), (m,))[:, None] for q in (length, width, back))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    u = np.concatenate([-back, length - back, length - back, -back], axis=1)
    w = 0.5 * width * np.array([-1.0, -1.0, 1.0, 1.0])[None, :]
    return polygons(np.stack([x[:, None] + c * u - s * w, y[:, None] + s * u + c * w], axis=-1))


class _State:
    """What ContractMonitor reads of a road user (attributes)."""

    def __init__(self, **kw) -> None:
        self.__dict__.update(kw)


def recorded_overlaps(rec: Recording, ego_id: int, traj: Trajectory, params: Params) -> list[dict]:
    """Where the ego on ``traj`` would meet another road user's recorded footprint, and why: "ego" (the other
    kept every assumption) or the rule it broke (e.g. "follower": it reached the ego from behind in its lane)."""
    vp = params.vehicle
    times = traj.times
    ego_fp = _footprint(traj.x, traj.y, traj.yaw, vp.length, vp.width, vp.rear_overhang)
    monitor = ContractMonitor(rec.road, params, vp.length, vp.rear_overhang, vp.width)
    others = [tr for tr in rec.tracks if tr.obj_id != ego_id]
    hits: dict[int, dict] = {}
    for i, t in enumerate(times):
        present = [tr for tr in others if tr.covers(t)]
        states = [_State(obj_id=tr.obj_id, cls=int(tr.obj_class), length=tr.length, width=tr.width,
                         **dict(zip(("x", "y", "yaw", "v", "a"), tr.state(t)))) for tr in present]
        ego = _State(x=float(traj.x[i]), y=float(traj.y[i]), yaw=float(traj.yaw[i]), v=float(traj.v[i]))
        monitor.observe(float(t), ego, states)
        if not states:
            continue
        fps = _footprint(np.array([s.x for s in states]), np.array([s.y for s in states]),
                         np.array([s.yaw for s in states]), np.array([s.length for s in states]),
                         np.array([s.width for s in states]), 0.5 * np.array([s.length for s in states]))
        for j in np.flatnonzero(intersects(ego_fp[i], fps)).tolist():
            st = states[j]
            if st.obj_id in hits:
                continue
            monitor.collided(float(t), st.obj_id)
            broke = monitor.broken(st.obj_id, until=float(t))
            kind = broke[0].rule.name.lower() if broke else "ego"
            hits[st.obj_id] = {"obj_id": st.obj_id, "t": round(float(t - times[0]), 2), "kind": kind}
    return list(hits.values())


# ----------------------------------------------------------------------------- the report
def summary(cycles: list[Cycle]) -> dict:
    """Shares, time-to-react, reasons, verification times against obstacle counts, overlaps."""
    n = len(cycles)
    if n == 0:
        return {"cycles": 0}
    ver = [c for c in cycles if c.verified]
    wall = np.array([c.wall_ms for c in cycles])
    cpu = np.array([c.cpu_ms for c in cycles])
    reasons: dict[str, int] = {}
    for c in cycles:
        if not c.verified:
            reasons[c.reason] = reasons.get(c.reason, 0) + 1
    kinds: dict[str, int] = {}
    for c in ver:
        for o in c.overlaps:
            kinds[o["kind"]] = kinds.get(o["kind"], 0) + 1
    bins = {}
    for lo, hi in ((0, 5), (5, 10), (10, 20), (20, 40), (40, 1000)):
        sel = [c.wall_ms for c in cycles if lo <= c.obstacles < hi]
        if sel:
            bins[f"{lo}-{hi - 1 if hi < 1000 else 'more'}"] = {"cycles": len(sel), "median_ms": float(np.median(sel)),
                                                              "p99_ms": float(np.percentile(sel, 99))}
    ttr = [c.time_to_react for c in ver]
    return {"cycles": n, "verified_share": len(ver) / n, "verified_in_full_share": sum(c.in_full for c in cycles) / n,
            "ceiling_share": sum(c.ceiling for c in cycles) / n,
            "time_to_react_median_s": float(np.median(ttr)) if ttr else None,
            "wall_ms_median": float(np.median(wall)), "wall_ms_p99": float(np.percentile(wall, 99)),
            "cpu_ms_median": float(np.median(cpu)), "cpu_ms_p99": float(np.percentile(cpu, 99)),
            "by_obstacles": bins, "reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])[:12]),
            "checked_cycles": sum(c.checked for c in cycles), "overlaps": kinds,
            "overlaps_ego_fault": kinds.get("ego", 0)}


def as_rows(cycles: list[Cycle]) -> list[dict]:
    return [asdict(c) for c in cycles]
