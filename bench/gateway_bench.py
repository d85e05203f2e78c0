"""Gateway benchmark: end-to-end latency and cycle jitter in real time on the in-process virtual bus.

    python bench/gateway_bench.py [--cycles 2000] [--objects 32] [--json PATH]

The gateway runs its own fixed-period loop (20 Hz, budget 30 ms) in a thread; a simulator thread plays the
vehicle (it executes GatewayCommand), 32 cars in platoons on the curved 3-lane map and a car-following
planner, sending EgoState at 50 Hz, object lists at 20 Hz and intended trajectories at 10 Hz.
Latency: from the last input frame sent before a GatewayCommand to the reception of that command (the
drain happens at the cycle start, so this is wait-for-cycle + compute + send). Jitter: deviation of the
command inter-arrival times from the period. CPU: the process' CPU time minus the simulator thread's,
per cycle. Both sides share one Python process (and the GIL), which is pessimistic for the gateway.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from gateway.app import Gateway  # noqa: E402
from gateway.codec import Codec  # noqa: E402
from gateway.config import Config, ZenohConfig  # noqa: E402
from hil_sim.frames import InputSender  # noqa: E402
from hil_sim.planners import NominalPlanner  # noqa: E402
from hil_sim.vehicle import VehicleModel  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--objects", type=int, default=32)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    cfg = Config(map_path="sample:curved_3lane", zenoh=ZenohConfig(enabled=False))
    ch = "fsgw-bench"
    gw_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    sim_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    codec = Codec()
    gw = Gateway(gw_bus, cfg, codec=codec)
    road = gw.verifier.road
    lanes = [road.lanes[k] for k in ("lane0", "lane1", "lane2")]
    cars = []
    per = [args.objects // 3 + (1 if i < args.objects % 3 else 0) for i in range(3)]
    for ln, n in zip(lanes, per):
        spacing = (ln.length - 20) / max(n + 1, 1)
        v = float(min(ln.speed_limit * 0.7, max((spacing - 5) / 1.6, 2.0)))
        cars += [(ln, 10 + (j + 1) * spacing, v) for j in range(n)]
    ego_lane = lanes[1]
    x, y = ego_lane.frame.to_cartesian(10 + 0.5 * (ego_lane.length - 20) / (per[1] + 1), 0.0)
    veh = VehicleModel(float(x), float(y), float(ego_lane.frame.heading_at(30.0)), 5.0)
    planner = NominalPlanner(road)
    sender = InputSender(sim_bus, codec)
    stop = threading.Event()
    th = threading.Thread(target=gw.run, args=(stop,), daemon=True)
    lat, arrivals = [], []
    last_input = [0.0]
    cmd = [cfg.hold_accel, 0.0]
    t_sim0 = time.monotonic()
    sim_cpu0 = [0.0]
    modes = []

    def objects_at(t):
        out = []
        for i, (ln, s, v) in enumerate(cars):
            sc = (s + v * t) % (ln.length - 5)
            px, py = ln.frame.to_cartesian(sc, 0.0)
            out.append({"ObjId": i + 1, "ObjClass": 1, "PosX": float(px), "PosY": float(py),
                        "Yaw": float(ln.frame.heading_at(sc)), "Speed": v, "LonAccel": 0.0, "Length": 4.5,
                        "Width": 1.9})
        return out

    def simulate():
        sim_cpu0[0] = time.thread_time()
        k = 0
        objs = objects_at(0.0)
        next_t = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            t = now - t_sim0
            ms = int(now * 1000) & 0xFFFFFFFF
            if k % 2 == 0:
                sender.ego(ms, veh.x, veh.y, veh.yaw, veh.v, veh.a, veh.v * veh.kappa, veh.kappa)
                last_input[0] = time.monotonic()
            if k % 5 == 0:
                objs = objects_at(t)
                sender.objects(ms, objs)
                last_input[0] = time.monotonic()
            if k % 10 == 0:
                tr = planner.plan(veh, objs, now)
                if tr is not None:
                    sender.trajectory(ms, tr)
                    last_input[0] = time.monotonic()
            while True:
                m = sim_bus.recv(timeout=0.0)
                if m is None:
                    break
                if m.arbitration_id == 0x200:
                    r = time.monotonic()
                    d = codec.decode(m, r)
                    lat.append(r - last_input[0])
                    arrivals.append(r)
                    modes.append(int(d.signals["Mode"]))
                    cmd[0], cmd[1] = d.signals["AccelRequest"], d.signals["CurvatureRequest"]
            veh.step(cmd[0], cmd[1], 0.01, substeps=2)
            k += 1
            next_t += 0.01
            stop.wait(max(0.0, next_t - time.monotonic()))
        sim_cpu0[0] = time.thread_time() - sim_cpu0[0]

    sim = threading.Thread(target=simulate, daemon=True)
    cpu0 = time.process_time()
    sim.start()
    th.start()
    t0 = time.monotonic()
    while len(arrivals) < args.cycles and time.monotonic() - t0 < args.cycles * cfg.period_s * 1.5 + 10:
        time.sleep(0.2)
        if len(arrivals) and len(arrivals) % 400 == 0:
            print(f"  {len(arrivals)} cycles", file=sys.stderr, flush=True)
    stop.set()
    th.join(2)
    sim.join(2)
    cpu = time.process_time() - cpu0 - sim_cpu0[0]
    gw.close()
    n = len(arrivals)
    lat_ms = np.array(lat) * 1e3
    gaps = np.diff(np.array(arrivals)) * 1e3 - cfg.period_s * 1e3
    res = {"cycles": n, "objects": args.objects,
           "latency_ms": {"median": float(np.median(lat_ms)), "p99": float(np.percentile(lat_ms, 99)),
                          "max": float(np.max(lat_ms))},
           "jitter_ms": {"p99": float(np.percentile(np.abs(gaps), 99)), "max": float(np.max(np.abs(gaps)))},
           "deadline_misses": gw.stats.deadline_misses, "cpu_ms_per_cycle": cpu * 1e3 / max(gw.stats.cycles, 1),
           "verified_cycles": gw.stats.verified, "verifications": gw.stats.verifications,
           "modes": {"STANDSTILL": modes.count(0), "NOMINAL": modes.count(1), "FAILSAFE": modes.count(2)}}
    print(f"cycles {n} with {args.objects} objects (20 Hz, budget {cfg.budget_s * 1e3:.0f} ms)")
    print(f"latency last input -> GatewayCommand: median {res['latency_ms']['median']:.2f} ms, "
          f"p99 {res['latency_ms']['p99']:.2f} ms, max {res['latency_ms']['max']:.2f} ms")
    print(f"cycle jitter: p99 {res['jitter_ms']['p99']:.2f} ms, max {res['jitter_ms']['max']:.2f} ms")
    print(f"deadline misses {res['deadline_misses']}, CPU per cycle {res['cpu_ms_per_cycle']:.2f} ms, "
          f"verified {res['verified_cycles']}/{res['verifications']}, modes {res['modes']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
    gw_bus.shutdown()
    sim_bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
