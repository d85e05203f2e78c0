"""Zenoh diagnostics: a side tap that can never block or slow the cycle.

The cycle hands records to ``publish`` (a deque append: bounded, drop-oldest); a separate thread owns the
Zenoh session, serialises to JSON and publishes. Keys (schema in DIAGNOSTICS.md):
``fsgw/<vehicle_id>/diag/cycle`` (every cycle), ``.../diag/status`` (1 Hz), ``.../diag/trajectory`` (each
adopted verified trajectory), ``.../diag/map`` (the lanes, at start and every 3 s, for viewers) and the
liveliness token ``fsgw/<vehicle_id>/alive``.
The session is peer mode with multicast scouting off and explicit endpoints; it declares no subscriber
and no queryable: nothing received over Zenoh can change the gateway's behaviour.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import threading
import time
from typing import Any

import numpy as np

from .config import ZenohConfig
from .taps import DropOldest

log = logging.getLogger("fsgw.diag")
SCHEMA_VERSION = 1


def zenoh_config(zc: ZenohConfig):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(zc.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(zc.connect)))
    tls = {"listen_certificate": zc.tls_certificate, "listen_private_key": zc.tls_private_key,
           "root_ca_certificate": zc.tls_root_ca}
    for key, path in tls.items():
        if path:
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(path))
    return conf


def _clean(x: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy -> Python, dataclasses -> dicts."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _clean(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return [v if not isinstance(v, float) or math.isfinite(v) else None for v in x.tolist()]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def trajectory_payload(verdict) -> dict:
    tr = verdict.trajectory
    fs = verdict.failsafe
    return {"schema": SCHEMA_VERSION, "t0": tr.t0, "dt": tr.dt, "failsafe_start_index": verdict.failsafe_start_index,
            "time_to_react": verdict.time_to_react, "maneuver": fs.maneuver.value if fs else None,
            "target_lane": fs.target_lane if fs else None, "qp_optimal": fs.qp_optimal if fs else None,
            "x": tr.x, "y": tr.y, "yaw": tr.yaw, "v": tr.v, "a": tr.a, "kappa": tr.kappa}


MAX_OBJECTS = 64              # objects per payload: the nearest to the ego


def objects_payload(scene) -> dict:
    """The verified scene's objects (map frame; at verification time), the nearest MAX_OBJECTS to the ego."""
    ego = scene.ego
    near = sorted(scene.obstacles, key=lambda o: math.hypot(o.x - ego.x, o.y - ego.y))[:MAX_OBJECTS]
    return {"schema": SCHEMA_VERSION, "t": ego.t, "count": len(scene.obstacles),
            "objects": [{"id": o.obj_id, "class": o.obj_class.name, "x": round(o.x, 2), "y": round(o.y, 2),
                         "yaw": round(o.yaw, 3), "v": round(o.v, 2), "length": o.length, "width": o.width}
                        for o in near]}


def map_payload(road, max_points: int = 200) -> dict:
    """The lanes as boundary polylines (map frame), decimated to at most ``max_points`` per lane."""
    lanes = []
    for lane in road.lanes.values():
        n = int(min(max_points, max(2, len(lane.centerline) * 2)))
        s = np.linspace(0.0, lane.length, n)
        half = np.full(n, lane.width / 2)
        lx, ly = lane.frame.to_cartesian(s, half)
        rx, ry = lane.frame.to_cartesian(s, -half)
        lanes.append({"id": lane.id, "kind": lane.kind, "width": lane.width,
                      "left": np.round(np.column_stack([lx, ly]), 2).tolist(),
                      "right": np.round(np.column_stack([rx, ry]), 2).tolist()})
    return {"schema": SCHEMA_VERSION, "name": road.name, "lanes": lanes}


MAP_PERIOD_S = 3.0           # late-joining viewers get the lanes within this time


class Diagnostics:
    """Publishes from its own thread; ``publish`` is O(1) and never waits."""

    def __init__(self, vehicle_id: str, zc: ZenohConfig, road=None) -> None:
        self.vid = vehicle_id
        self.zc = zc
        self.map_doc = map_payload(road) if road is not None else None
        self.queue = DropOldest(zc.queue_size)
        self.published = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.ready = threading.Event()

    @property
    def dropped(self) -> int:
        return self.queue.dropped

    def publish(self, kind: str, payload: Any) -> None:
        self.queue.put((kind, payload))

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="fsgw-diag", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self.queue.wake()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        try:
            import zenoh

            session = zenoh.open(zenoh_config(self.zc))
        except Exception as exc:  # noqa: BLE001 - diagnostics must never take the gateway down
            log.error("zenoh session could not be opened: %s", exc)
            self.ready.set()
            return
        token = None
        pubs = {}
        try:
            token = session.liveliness().declare_token(f"fsgw/{self.vid}/alive")
            for kind in ("cycle", "status", "trajectory", "objects", "map"):
                pubs[kind] = session.declare_publisher(f"fsgw/{self.vid}/diag/{kind}",
                                                       congestion_control=zenoh.CongestionControl.DROP)
            self.ready.set()
            map_t = -math.inf
            while not self._stop.is_set():
                self.queue.wait(0.2)
                if self.map_doc is not None and time.monotonic() - map_t >= MAP_PERIOD_S:
                    map_t = time.monotonic()
                    try:
                        pubs["map"].put(self._encode("map", self.map_doc))
                        self.published += 1
                    except Exception as exc:  # noqa: BLE001
                        self.errors += 1
                        log.warning("diagnostics publish failed: %s", exc)
                for kind, payload in self.queue.drain():
                    try:
                        body = self._encode(kind, payload)
                        pubs[kind].put(body)
                        self.published += 1
                    except Exception as exc:  # noqa: BLE001
                        self.errors += 1
                        log.warning("diagnostics publish failed: %s", exc)
        finally:
            try:
                if token is not None:
                    token.undeclare()
                session.close()
            except Exception:  # noqa: BLE001
                pass

    def _encode(self, kind: str, payload: Any) -> bytes:
        if kind == "trajectory":
            doc = trajectory_payload(payload)
        elif kind == "objects":
            doc = objects_payload(payload)
        else:
            doc = _clean(payload)
            if isinstance(doc, dict):
                doc.setdefault("schema", SCHEMA_VERSION)
        doc["vehicle_id"] = self.vid
        return json.dumps(_clean(doc), separators=(",", ":"), allow_nan=False).encode()
