"""The vehicle side of the CAN contract: encodes EgoState, ObjectList* and IntendedTraj* with counters
and CRCs, and decodes the gateway's outputs. Uses the same DBC as the gateway."""

from __future__ import annotations

import math
import time
from typing import Iterable

import can

from gateway.codec import Codec, Decoded
from gateway.secoc import SYNC_PERIOD_S, Keys, gateway_view, inputs_view

MAX_SENSOR_RANGE = 1000.0       # [m] ObjectListHeader.SensorRange's largest value
INPUTS = ("EgoState", "ObjectListHeader", "ObjectData", "IntendedTrajHeader", "IntendedTrajPoint")


def signing_codecs(keys: Keys | None = None) -> tuple[Codec, Codec]:
    """The gateway's codec and the simulated vehicle's, both with SecOC under ``keys`` (default: the
    simulation keys)."""
    keys = keys or Keys.for_simulation()
    start = time.time_ns() // 1000
    return Codec(secoc=gateway_view(keys, start)), Codec(secoc=inputs_view(keys, start))


class InputSender:
    """Sends the gateway's inputs on ``bus`` (counters per message, as a well-behaved node; with a SecOC
    codec, every sender's FreshnessSync before its first frame and then every SYNC_PERIOD_S)."""

    def __init__(self, bus: can.BusABC, codec: Codec | None = None) -> None:
        self.bus = bus
        self.codec = codec or Codec()
        self.counters = {n: 0 for n in INPUTS}
        self.list_id = 0
        self.traj_id = 0
        self._sync_counter = 0
        self._last_sync: dict = {}

    def sync(self, t_ms: int, name: str) -> None:
        """The FreshnessSync of ``name``'s sender when it is due (by the sender's clock)."""
        sec = self.codec.secoc
        if sec is None:
            return
        node = self.codec.sender[name]
        last = self._last_sync.get(node)
        if last is not None and 0 <= (t_ms - last) % 2 ** 32 < SYNC_PERIOD_S * 1000:
            return
        self._last_sync[node] = t_ms
        self.send(self.codec.encode_sync(node, self._sync_counter))
        self._sync_counter = (self._sync_counter + 1) % 16

    def frame(self, name: str, signals: dict) -> can.Message:
        msg = self.codec.encode(name, signals, self.counters[name])
        self.counters[name] = (self.counters[name] + 1) % 16
        return msg

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)

    def ego(self, t_ms: int, x, y, yaw, v, a=0.0, yaw_rate=0.0, kappa=0.0) -> None:
        self.sync(t_ms, "EgoState")
        self.send(self.frame("EgoState", {"TimestampMs": t_ms, "PosX": x, "PosY": y,
                                          "Yaw": math.remainder(yaw, 2 * math.pi), "Speed": v, "LonAccel": a,
                                          "YawRate": yaw_rate, "Curvature": kappa}))

    def objects(self, t_ms: int, objs: Iterable[dict], sensor_range: float = MAX_SENSOR_RANGE) -> list[can.Message]:
        """An object list complete within ``sensor_range`` metres of the ego (ObjectListHeader.SensorRange)."""
        objs = list(objs)
        self.sync(t_ms, "ObjectListHeader")
        self.list_id = (self.list_id + 1) % 65536
        frames = [self.frame("ObjectListHeader", {"TimestampMs": t_ms, "ListId": self.list_id,
                                                  "NumObjects": len(objs),
                                                  "SensorRange": min(max(sensor_range, 0.0), MAX_SENSOR_RANGE)})]
        for i, o in enumerate(objs):
            sig = {"ListId": self.list_id, "ObjIndex": i}
            sig.update(o)
            sig["Yaw"] = math.remainder(sig.get("Yaw", 0.0), 2 * math.pi)
            frames.append(self.frame("ObjectData", sig))
        for f in frames:
            self.send(f)
        return frames

    def trajectory(self, t_ms: int, traj, dt_ms: int | None = None) -> list[can.Message]:
        """A verifier.Trajectory (or anything with x, y, yaw, v, a, kappa arrays) as IntendedTraj*."""
        self.sync(t_ms, "IntendedTrajHeader")
        self.traj_id = (self.traj_id + 1) % 65536
        n = min(len(traj.x), 100)
        frames = [self.frame("IntendedTrajHeader", {"TimestampMs": t_ms, "TrajId": self.traj_id, "NumPoints": n,
                                                    "DtMs": dt_ms or int(round(traj.dt * 1000))})]
        for i in range(n):
            frames.append(self.frame("IntendedTrajPoint", {
                "TrajId": self.traj_id, "PointIndex": i, "PosX": float(traj.x[i]), "PosY": float(traj.y[i]),
                "Yaw": math.remainder(float(traj.yaw[i]), 2 * math.pi), "Speed": float(traj.v[i]),
                "LonAccel": max(-20.0, min(20.0, float(traj.a[i]))),
                "Curvature": max(-0.3, min(0.3, float(traj.kappa[i])))}))
        for f in frames:
            self.send(f)
        return frames


def read_outputs(bus: can.BusABC, codec: Codec, arrival: float = 0.0) -> list[Decoded]:
    """Every gateway frame waiting on ``bus`` (decoded and checked; bad ones raise DecodeError); frames with
    IDs outside the DBC are not the gateway's and are skipped."""
    out = []
    while True:
        msg = bus.recv(timeout=0.0)
        if msg is None:
            return out
        if msg.arbitration_id in codec.by_id:
            out.append(codec.decode(msg, arrival))
