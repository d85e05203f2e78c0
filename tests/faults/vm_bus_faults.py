"""Runs INSIDE the virtme-ng VM, next to `fsgw run` on vcan0: feeds valid inputs, records the gateway's
GatewayCommand and GatewayStatus, floods the bus with foreign frames (cangen), injects an error-frame
storm, then deletes and recreates vcan0.
Writes a JSON timeline to argv[1]. Phases are in seconds after the gateway's first GatewayStatus."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import can
import numpy as np

from gateway.codec import DecodeError
from hil_sim.frames import InputSender, signing_codecs
from verifier import Trajectory

FLOOD = (4.0, 10.0)           # cangen: foreign frames (ID 0x3A5) as fast as the VM sends them
STORM = (12.0, 22.0)          # error frames every tick
GONE = (30.0, 34.0)           # vcan0 deleted, then recreated
END = 50.0
TICK = 0.04                   # the emulated VM is slow: low rates, wide timeouts in the gateway's config


def open_bus():
    """vcan0 with kernel filters for the gateway's outputs (the flood never reaches this process either)."""
    ids = (0x200, 0x220, 0x0F0)                          # GatewayCommand, GatewayStatus, FreshnessSync
    return can.Bus(interface="socketcan", channel="vcan0", fd=True, receive_own_messages=False, ignore_config=True,
                   can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])


def main(out: str) -> int:
    codec = signing_codecs()[1]                          # the inputs signed under the simulation keys (SecOC)
    ids = {codec.by_name[n].frame_id: n for n in ("GatewayCommand", "GatewayStatus", "FreshnessSync")}
    bus = open_bus()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 600:                   # the gateway is up when it sends GatewayStatus
        m = bus.recv(timeout=1.0)
        if m is not None and ids.get(m.arbitration_id) == "FreshnessSync":
            codec.decode(m, 0.0)                         # the gateway's freshness value, sent first
        if m is not None and ids.get(m.arbitration_id) == "GatewayStatus":
            break
    sender = InputSender(bus, codec)
    t0 = time.monotonic()
    log = {"cmd": [], "status": [], "send_errors": 0, "storm_frames": 0, "events": {}}
    x, v, k = 30.0, 8.0, 0
    gone = False
    flood = None
    while (t := time.monotonic() - t0) < END:
        if FLOOD[0] <= t < FLOOD[1] and flood is None:
            flood = subprocess.Popen(["cangen", "vcan0", "-I", "3A5", "-L", "8", "-D", "i", "-g", "0", "-i"])
            log["events"]["flood_on"] = t
        if t >= FLOOD[1] and flood is not None and flood.poll() is None:
            flood.terminate()
            flood.wait()
            log["events"]["flood_off"] = time.monotonic() - t0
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
                    try:
                        d = codec.decode(m, t)
                    except DecodeError as exc:                 # counted; the test asserts there are none
                        log["decode_errors"] = log.get("decode_errors", 0) + 1
                        log["events"].setdefault("first_decode_error", [t, str(exc)])
                        continue
                    if name == "FreshnessSync":
                        continue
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
