"""What the viewers know about each vehicle, from the diagnostics on ``fsgw/**`` (schema in DIAGNOSTICS.md).

Every payload is untrusted: it is size-checked, parsed, and each field type-checked before use; anything
malformed, oversized or on an unknown key is counted and dropped. Memory is bounded: at most
``MAX_VEHICLES`` vehicles, each with fixed-length histories.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable

MAX_PAYLOAD = 512 * 1024              # bytes; a trajectory of 255 points is ~30 kB, a map ~100 kB
MAX_VEHICLES = 64
SERIES_LEN = 600                      # cycle-time samples kept (30 s at 20 Hz)
TIMELINE_S = 300.0                    # mode timeline: the last five minutes
TIMELINE_LEN = 2000
EVENTS_LEN = 100                      # fault changes and interventions kept per vehicle
SILENT_LOST_S = 2.0                   # alive but nothing received for this long: shown lost
MAX_POINTS = 400                      # per polyline kept from a trajectory or a lane
MAX_LANES = 128
MAX_OBJECTS = 64                      # objects kept from one objects payload
MODES = ("STANDSTILL", "NOMINAL", "FAILSAFE")
VERDICTS = ("VERIFIED", "NOT_VERIFIED")
STAGES = ("frame", "prediction", "intended_check", "failsafe", "total")
_VID = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
_KEY = re.compile(r"^fsgw/([^/]+)/(?:diag/(cycle|status|trajectory|objects|map)|(alive))$")


class Malformed(ValueError):
    """A payload that does not follow the schema."""


def _num(d: dict, key: str, required: bool = False) -> float | None:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        if required or (v is not None and key in d):
            raise Malformed(f"{key}: expected a finite number, got {type(v).__name__}")
        return None
    return float(v)


def _str(d: dict, key: str, choices: tuple[str, ...] | None = None, maxlen: int = 300) -> str:
    v = d.get(key, "")
    if not isinstance(v, str):
        raise Malformed(f"{key}: expected a string")
    if choices is not None and v not in choices:
        raise Malformed(f"{key}: {v[:40]!r} not one of {choices}")
    return v[:maxlen]


def _polyline(xs: Any, ys: Any) -> list[list[float]]:
    if not isinstance(xs, list) or not isinstance(ys, list) or len(xs) != len(ys):
        raise Malformed("x/y: expected two lists of equal length")
    step = max(1, math.ceil(len(xs) / MAX_POINTS))
    out = []
    for x, y in zip(xs[::step], ys[::step]):
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) and math.isfinite(x) and math.isfinite(y):
            out.append([round(float(x), 2), round(float(y), 2)])
    return out


def _points(v: Any) -> list[list[float]]:
    if not isinstance(v, list):
        raise Malformed("expected a list of [x, y] points")
    pts = [p for p in v if isinstance(p, list) and len(p) == 2]
    return _polyline([p[0] for p in pts], [p[1] for p in pts])


def _percentile(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    s = sorted(xs)
    k = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


@dataclass
class VehicleView:
    """One vehicle's live state and bounded histories."""

    vid: str
    first_seen: float
    alive: bool | None = None               # from the liveliness token (None: not seen yet)
    alive_changed: float = 0.0
    last_rx: float = 0.0                    # local clock of the last payload
    cycles_received: int = 0
    last: dict = field(default_factory=dict)          # the latest cycle record (validated subset)
    status: dict = field(default_factory=dict)
    trajectory: dict | None = None
    objects: list = field(default_factory=list)      # [x, y, yaw, length, width, class] of the verified scene
    lanes: list = field(default_factory=list)
    map_rev: int = 0
    ego: dict | None = None
    budget_ms: float | None = None
    ttr_in_execution: float | None = None
    series: deque = field(default_factory=lambda: deque(maxlen=SERIES_LEN))
    timeline: deque = field(default_factory=lambda: deque(maxlen=TIMELINE_LEN))
    faults: set = field(default_factory=set)
    fault_events: deque = field(default_factory=lambda: deque(maxlen=EVENTS_LEN))
    interventions: deque = field(default_factory=lambda: deque(maxlen=EVENTS_LEN))
    interventions_total: int = 0
    run: int = 1                            # a gateway that restarted (its clock or cycle count went back) is a new run
    restarts: deque = field(default_factory=lambda: deque(maxlen=EVENTS_LEN))


class FleetStore:
    """Thread-safe: Zenoh callbacks ingest, the web server and ``fsgw top`` take snapshots."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.vehicles: dict[str, VehicleView] = {}
        self.counters: Counter = Counter()
        self.last_error = ""
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ ingest
    def ingest(self, key: str, payload: bytes | bytearray | memoryview | str) -> bool:
        """One sample on ``fsgw/**``; True if it was used. Never raises."""
        try:
            with self._lock:
                return self._ingest(str(key), payload)
        except Exception as exc:  # noqa: BLE001 - a viewer must survive anything on the wire
            self.counters["malformed"] += 1
            self.last_error = f"{key}: {exc}"[:300]
            return False

    def _ingest(self, key: str, payload) -> bool:
        self.counters["received"] += 1
        m = _KEY.match(key)
        if m is None:
            self.counters["unknown_key"] += 1
            return False
        vid, kind = m.group(1), m.group(2)
        if not _VID.match(vid):
            self.counters["bad_vehicle_id"] += 1
            return False
        if m.group(3):                                  # a put on the liveliness key itself
            return self._alive(vid, True)
        if len(payload) > MAX_PAYLOAD:
            self.counters["oversized"] += 1
            self.last_error = f"{key}: payload of {len(payload)} bytes > {MAX_PAYLOAD}"
            return False
        try:
            doc = json.loads(bytes(payload) if not isinstance(payload, str) else payload)
            if not isinstance(doc, dict):
                raise Malformed("payload is not a JSON object")
            v = self._vehicle(vid)
            if v is None:
                return False
            {"cycle": self._cycle, "status": self._status, "trajectory": self._trajectory,
             "objects": self._objects, "map": self._map}[kind](v, doc)
        except (ValueError, TypeError, KeyError, RecursionError) as exc:
            self.counters["malformed"] += 1
            self.last_error = f"{key}: {exc}"[:300]
            return False
        v.last_rx = self.clock()
        self.counters["accepted"] += 1
        return True

    def liveliness(self, key: str, alive: bool) -> None:
        """A liveliness token appeared (PUT) or went away (DELETE)."""
        try:
            with self._lock:
                m = _KEY.match(str(key))
                if m is None or not m.group(3) or not _VID.match(m.group(1)):
                    self.counters["unknown_key"] += 1
                    return
                self._alive(m.group(1), alive)
        except Exception:  # noqa: BLE001
            self.counters["malformed"] += 1

    def _alive(self, vid: str, alive: bool) -> bool:
        v = self._vehicle(vid)
        if v is None:
            return False
        if v.alive != alive:
            v.alive = alive
            v.alive_changed = self.clock()
        return True

    def _vehicle(self, vid: str) -> VehicleView | None:
        v = self.vehicles.get(vid)
        if v is None:
            if len(self.vehicles) >= MAX_VEHICLES:
                lost = [x for x in self.vehicles.values() if not self._is_alive(x)]
                if not lost:
                    self.counters["too_many_vehicles"] += 1
                    return None
                del self.vehicles[min(lost, key=lambda x: x.last_rx).vid]   # forget the longest-lost one
            v = self.vehicles[vid] = VehicleView(vid, self.clock())
            v.last_rx = self.clock()
        return v

    def _cycle(self, v: VehicleView, d: dict) -> None:
        cyc = d.get("cycle")
        if isinstance(cyc, bool) or not isinstance(cyc, int) or cyc < 0:
            raise Malformed("cycle: expected a non-negative integer")
        t = _num(d, "t", required=True)
        mode = _str(d, "mode", MODES)
        verdict = _str(d, "verdict", VERDICTS)
        reason = _str(d, "reason")
        ttr = _num(d, "time_to_react")
        faults = d.get("faults", [])
        if not isinstance(faults, list) or not all(isinstance(f, str) and len(f) <= 40 for f in faults):
            raise Malformed("faults: expected a list of names")
        stages = d.get("stages_ms", {})
        if not isinstance(stages, dict):
            raise Malformed("stages_ms: expected an object")
        st = {k: _num(stages, k) for k in STAGES}
        cycle_ms = _num(d, "cycle_ms")
        ego = d.get("ego")
        if isinstance(ego, dict):
            e = {k: _num(ego, k) for k in ("x", "y", "yaw", "v")}
            v.ego = e if None not in e.values() else v.ego
        budget = _num(d, "budget_ms")
        if budget is not None:
            v.budget_ms = budget
        if v.last and (t < v.last["t"] or cyc < v.last["cycle"]):
            self._new_run(v, t)
        prev_mode = v.last.get("mode")
        if ttr is not None and verdict == "VERIFIED":
            v.ttr_in_execution = ttr
        v.last = {"cycle": cyc, "t": t, "mode": mode, "verdict": verdict, "reason": reason, "time_to_react": ttr,
                  "faults": sorted(set(faults)), "traj_id": d.get("traj_id") if isinstance(d.get("traj_id"), int)
                  else None}
        v.cycles_received += 1
        v.series.append([t, cycle_ms] + [st[k] for k in STAGES])
        if v.timeline and v.timeline[-1][2] == mode and v.timeline[-1][3] == verdict and t >= v.timeline[-1][1]:
            v.timeline[-1][1] = t
        else:
            v.timeline.append([t, t, mode, verdict])
        while v.timeline and v.timeline[0][1] < t - TIMELINE_S:
            v.timeline.popleft()
        now_faults = set(faults)
        for f in sorted(now_faults - v.faults):
            v.fault_events.append({"t": t, "fault": f, "event": "raised"})
        for f in sorted(v.faults - now_faults):
            v.fault_events.append({"t": t, "fault": f, "event": "cleared"})
        v.faults = now_faults
        if mode == "FAILSAFE" and prev_mode == "NOMINAL":     # the gateway's definition of an intervention
            v.interventions_total += 1
            v.interventions.append({"t": t, "cycle": cyc, "reason": reason, "time_to_react": v.ttr_in_execution})

    def _new_run(self, v: VehicleView, t: float) -> None:
        """The gateway restarted: its histories start again (the old run's times are another clock's);
        the totals and the event lists carry on, the restart noted in both."""
        v.restarts.append({"run": v.run + 1, "after_t": v.last["t"], "t": t, "local_t": self.clock()})
        v.fault_events.append({"t": t, "fault": "RESTART", "event": f"run {v.run + 1}"})
        v.run += 1
        v.series.clear()
        v.timeline.clear()
        v.faults = set()
        v.trajectory = None
        v.objects = []
        v.ttr_in_execution = None
        v.last = {}

    def _status(self, v: VehicleView, d: dict) -> None:
        keep = {}
        for k in ("uptime_s", "cycles", "verifications", "verified", "deadline_misses", "budget_exhausted",
                  "interventions", "frames"):
            keep[k] = _num(d, k)
        rej = d.get("rejected", {})
        if isinstance(rej, dict):
            keep["rejected"] = {str(k)[:40]: int(x) for k, x in list(rej.items())[:32]
                                if isinstance(x, int) and not isinstance(x, bool)}
        v.status = keep

    def _objects(self, v: VehicleView, d: dict) -> None:
        objs = d.get("objects")
        if not isinstance(objs, list):
            raise Malformed("objects: expected a list")
        kept = []
        for o in objs[:MAX_OBJECTS]:
            if not isinstance(o, dict):
                raise Malformed("objects: expected objects")
            box = [_num(o, k, required=True) for k in ("x", "y", "yaw", "length", "width")]
            if not (0 < box[3] <= 100 and 0 < box[4] <= 20):
                raise Malformed("objects: length/width out of range")
            kept.append(box + [_str(o, "class", maxlen=20)])
        v.objects = kept

    def _trajectory(self, v: VehicleView, d: dict) -> None:
        pts = _polyline(d.get("x"), d.get("y"))
        k = d.get("failsafe_start_index")
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise Malformed("failsafe_start_index: expected a non-negative integer")
        n = len(d["x"]) if d.get("x") else 1
        k_kept = round(k * len(pts) / max(n, 1))
        man = d.get("maneuver")
        v.trajectory = {"t0": _num(d, "t0"), "intended": pts[:k_kept + 1], "failsafe": pts[k_kept:],
                        "time_to_react": _num(d, "time_to_react"),
                        "maneuver": man[:20] if isinstance(man, str) else None}

    def _map(self, v: VehicleView, d: dict) -> None:
        lanes = d.get("lanes")
        if not isinstance(lanes, list):
            raise Malformed("lanes: expected a list")
        out = []
        for lane in lanes[:MAX_LANES]:
            if not isinstance(lane, dict):
                raise Malformed("lanes: expected objects")
            out.append({"id": str(lane.get("id", ""))[:40], "kind": str(lane.get("kind", ""))[:20],
                        "left": _points(lane.get("left")), "right": _points(lane.get("right"))})
        if out != v.lanes:
            v.lanes = out
            v.map_rev += 1

    # ------------------------------------------------------------------ read
    def lanes(self, vid: str) -> dict | None:
        with self._lock:
            v = self.vehicles.get(vid)
            return None if v is None else {"vid": vid, "map_rev": v.map_rev, "lanes": v.lanes}

    def _is_alive(self, v: VehicleView) -> bool:
        return bool(v.alive) and self.clock() - v.last_rx < SILENT_LOST_S

    def snapshot(self, detail: bool = True) -> dict:
        """A JSON-able picture of the fleet (``detail``: histories and geometry too)."""
        with self._lock:
            now = self.clock()
            out = []
            for v in sorted(self.vehicles.values(), key=lambda x: x.vid):
                ms = [s[1] for s in v.series if s[1] is not None]
                alive = self._is_alive(v)
                doc = {"vid": v.vid, "alive": alive,
                       "state": "alive" if alive else ("lost" if v.alive is not None or v.cycles_received else
                                                       "unknown"),
                       "since_s": now - (v.alive_changed if v.alive is not None else v.first_seen),
                       "silent_s": now - v.last_rx, "cycles_received": v.cycles_received, "last": dict(v.last),
                       "faults": sorted(v.faults), "budget_ms": v.budget_ms, "ttr_in_execution": v.ttr_in_execution,
                       "cycle_ms": {"median": _percentile(ms, 50), "p99": _percentile(ms, 99), "n": len(ms)},
                       "interventions_total": v.interventions_total, "interventions": list(v.interventions)[-20:],
                       "status": dict(v.status), "run": v.run, "restarts": list(v.restarts)[-10:]}
                if detail:
                    doc.update(series=[list(s) for s in v.series], timeline=[list(s) for s in v.timeline],
                               fault_events=list(v.fault_events)[-30:], trajectory=v.trajectory, objects=v.objects,
                               map_rev=v.map_rev, ego=v.ego)
                out.append(doc)
            return {"t": time.time(), "vehicles": out, "counters": dict(self.counters), "last_error": self.last_error}
