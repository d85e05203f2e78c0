"""Runs INSIDE the virtme-ng VM, next to `fsgw run` on vcan0: feeds valid inputs, records the gateway's
GatewayCommand and GatewayStatus, injects an error-frame storm, then deletes and recreates vcan0.
Writes a JSON timeline to argv[1]. Phases are in seconds after the gateway's first GatewayStatus."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import can
import numpy as np

from gateway.codec import Codec
from hil_sim.frames import InputSender
from verifier import Trajectory

STORM = (12.0, 22.0)          # error frames every tick
GONE = (30.0, 34.0)           # vcan0 deleted, then recreated
END = 50.0
TICK = 0.04                   # the emulated VM is slow: low rates, wide timeouts in the gateway's config


def open_bus():
    return can.Bus(interface="socketcan", channel="vcan0", fd=True, receive_own_messages=False, ignore_config=True)


def main(out: str) -> int:
    codec = Codec()
    ids = {codec.by_name[n].frame_id: n for n in ("GatewayCommand", "GatewayStatus")}
    bus = open_bus()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 600:                   # the gateway is up when it sends GatewayStatus
        m = bus.recv(timeout=1.0)
        if m is not None and ids.get(m.arbitration_id) == "GatewayStatus":
            break
    sender = InputSender(bus, codec)
    t0 = time.monotonic()
    log = {"cmd": [], "status": [], "send_errors": 0, "storm_frames": 0, "events": {}}
    x, v, k = 30.0, 8.0, 0
    gone = False
    while (t := time.monotonic() - t0) < END:
        if GONE[0] <= t < GONE[1] and not gone:
            subprocess.run(["ip", "link", "del", "dev", "vcan0"], check=True)
            log["events"]["deleted"] = t
            gone = True
        if t >= GONE[1] and gone:
            for cmd in (["ip", "link", "add", "dev", "vcan0", "type", "vcan"],
                        ["ip", "link", "set", "vcan0", "mtu", "72"], ["ip", "link", "set", "vcan0", "up"]):
                subprocess.run(cmd, check=True)
            log["events"]["recreated"] = time.monotonic() - t0
            gone = False
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001
                pass
            bus = open_bus()
            sender.bus = bus
        ms = int((t0 + t) * 1000) & 0xFFFFFFFF
        x = 30.0 + v * t                                 # where the vehicle is at its timestamp (a slow VM too)
        try:
            if not gone:
                sender.ego(ms, x, -1.75, 0.0, v)
                if k % 3 == 0:
                    sender.objects(ms, [])
                if k % 6 == 0:
                    n = 31
                    s = x + v * 0.1 * np.arange(n)
                    sender.trajectory(ms, Trajectory(t0 + t, 0.1, s, np.full(n, -1.75), np.zeros(n),
                                                     np.full(n, v), np.zeros(n), np.zeros(n)))
                if STORM[0] <= t < STORM[1]:
                    bus.send(can.Message(is_error_frame=True, arbitration_id=0x040, dlc=8,
                                         data=bytes([0, 0, 0x10, 0, 0, 0, 0, 0]), is_extended_id=False))
                    log["storm_frames"] += 1
                while (m := bus.recv(timeout=0.0)) is not None:
                    name = ids.get(m.arbitration_id)
                    if name is None:
                        continue
                    d = codec.decode(m, t)
                    if name == "GatewayCommand":
                        log["cmd"].append([t, int(d.signals["Mode"])])
                    else:
                        log["status"].append([t, int(d.signals["FaultFlags"]), int(d.signals["State"])])
        except (can.CanError, OSError) as exc:
            log["send_errors"] += 1
            log["events"].setdefault("first_error", [t, str(exc)])
        k += 1
        time.sleep(max(0.0, TICK - ((time.monotonic() - t0) - t)))
    with open(out, "w") as f:
        json.dump(log, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
