"""Gateway benchmark: end-to-end latency and cycle jitter in real time, the simulator as its own process.

    python bench/gateway_bench.py [--cycles 2000] [--objects 32] [--json PATH] [--transport process|virtual]

The gateway runs its own fixed-period loop (20 Hz, budget 30 ms, every frame signed: SecOC); a
simulator plays the vehicle (it executes GatewayCommand), 32 cars in platoons on the curved 3-lane map
and a car-following planner, sending EgoState at 50 Hz, object lists at 20 Hz and intended trajectories
at 10 Hz.
``--transport process`` (default as root): the simulator is its own process, as on a vehicle, and the two
talk over python-can's udp_multicast bus inside a network namespace the bench creates (nothing leaves the
machine). ``--transport virtual``: the simulator is a thread of the same process on the in-process
virtual bus (no root needed; the simulator's Python then competes with the verifier for the GIL, which
is pessimistic for the gateway).
Latency: from the last input frame sent before a GatewayCommand to the reception of that command (in
process mode its arrival at the simulator's socket, stamped by the kernel): wait for the cycle start +
command + bus. The gateway's receiver thread decodes frames as they arrive and its cycle is phase-locked
to the object lists (gateway/schedule.py), so the wait is short once locked. Jitter: deviation of the
command inter-arrival times from the period, after the first 10 commands (start-up). CPU: the process'
CPU time (minus the simulator thread's in virtual mode), per cycle.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the gateway runs (gateway/__init__.py)

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import write_json  # noqa: E402
from bench.stall_probe import StallProbe, stall_counts  # noqa: E402

import can  # noqa: E402

from gateway.app import Gateway  # noqa: E402
from gateway.runtime import realtime_tuning  # noqa: E402
from gateway.config import Config, ZenohConfig  # noqa: E402
from hil_sim.frames import InputSender, signing_codecs  # noqa: E402
from hil_sim.planners import NominalPlanner  # noqa: E402
from hil_sim.vehicle import VehicleModel  # noqa: E402


STARTUP_CYCLES = 10        # left out of the jitter statistic (the cycles of the start-up transient)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--objects", type=int, default=32)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--transport", choices=["process", "virtual"],
                    default="process" if os.geteuid() == 0 else "virtual")
    ap.add_argument("--sim-side", type=Path, help=argparse.SUPPRESS)   # internal: the simulator process
    args = ap.parse_args(argv)
    if args.transport == "process" and args.sim_side is None and not os.environ.get("FSGW_BENCH_NETNS"):
        from hil_sim.transports import Netns

        with Netns() as ns:                           # re-run this bench inside a private namespace
            env = dict(os.environ, FSGW_BENCH_NETNS="1")
            return subprocess.run(ns.prefix() + [sys.executable, *sys.argv], env=env).returncode
    if args.sim_side is not None:
        return sim_side(args)
    if args.transport == "process":
        return gateway_side(args)
    cfg = Config(map_path="sample:curved_3lane", zenoh=ZenohConfig(enabled=False))
    ch = "fsgw-bench"
    gw_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    sim_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    gw_codec, codec = signing_codecs()                 # every frame signed (SecOC), as on the vehicle
    gw = Gateway(gw_bus, cfg, codec=gw_codec)
    realtime_tuning()                                  # as the service does after start-up
    sim = Sim(gw.verifier.road, sim_bus, codec, args.objects, cfg.command.hold_accel)
    stop = threading.Event()
    th = threading.Thread(target=gw.run, args=(stop,), daemon=True)
    sim_cpu = [0.0]

    def simulate() -> None:
        c0 = time.thread_time()
        sim.run(args.cycles, args.cycles * cfg.period_s * 1.5 + 10)
        sim_cpu[0] = time.thread_time() - c0

    st = threading.Thread(target=simulate, daemon=True)
    probe = StallProbe().start()
    cpu0 = time.process_time()
    st.start()
    th.start()
    st.join()
    stop.set()
    th.join(2)
    cpu = time.process_time() - cpu0 - sim_cpu[0]
    stalls = probe.stop()
    gw.close()
    gw_bus.shutdown()
    sim_bus.shutdown()
    return report(args, cfg, gw, sim.lat, sim.arrivals, sim.modes, cpu,
                  "simulator thread in the same process (virtual bus)", sim.age, stalls)


class Sim:
    """The vehicle side: the ego model, platoons of cars, the planner, the input frames (as a thread of the
    bench or as its own process)."""

    def __init__(self, road, bus, codec, n_objects: int, hold_accel: float) -> None:
        lanes = [road.lanes[k] for k in ("lane0", "lane1", "lane2")]
        per = [n_objects // 3 + (1 if i < n_objects % 3 else 0) for i in range(3)]
        self.cars = []
        for ln, n in zip(lanes, per):
            spacing = (ln.length - 20) / max(n + 1, 1)
            v = float(min(ln.speed_limit * 0.7, max((spacing - 5) / 1.6, 2.0)))
            self.cars += [(ln, 10 + (j + 1) * spacing, v) for j in range(n)]
        ego_lane = lanes[1]
        x, y = ego_lane.frame.to_cartesian(10 + 0.5 * (ego_lane.length - 20) / (per[1] + 1), 0.0)
        self.veh = VehicleModel(float(x), float(y), float(ego_lane.frame.heading_at(30.0)), 5.0)
        self.planner = NominalPlanner(road)
        self.sender = InputSender(bus, codec)
        self.bus, self.codec = bus, codec
        self.cmd = [hold_accel, 0.0]
        self.kernel_stamps = False
        self.lat, self.arrivals, self.modes, self.age = [], [], [], []

    def objects_at(self, t):
        out = []
        for i, (ln, s, v) in enumerate(self.cars):
            sc = (s + v * t) % (ln.length - 5)
            px, py = ln.frame.to_cartesian(sc, 0.0)
            out.append({"ObjId": i + 1, "ObjClass": 1, "PosX": float(px), "PosY": float(py),
                        "Yaw": float(ln.frame.heading_at(sc)), "Speed": v, "LonAccel": 0.0, "Length": 4.5,
                        "Width": 1.9})
        return out

    def _command(self, m, sent: list[float]) -> None:
        r = time.monotonic()
        if self.kernel_stamps:
            # the frame's arrival at the socket (SO_TIMESTAMPNS, wall clock), not when this loop got to it:
            # the simulator's own work (planning, sending bursts) must not count as the gateway's latency
            r -= min(max(0.0, time.time() - m.timestamp), 0.05)
        try:
            d = self.codec.decode(m, r)
        except Exception:  # noqa: BLE001 - the gateway's frames are checked elsewhere
            return
        # the cycle drained the bus at its start, stamped in the command (same monotonic clock: one
        # machine); the last input frame of that cycle was sent just before it
        stamp_ms = int(d.signals["TimestampMs"])
        start = (int(r * 1000) - ((int(r * 1000) - stamp_ms) % 2 ** 32)) / 1000.0
        before = [t for t in sent if t <= start + 0.0005]
        if before:
            self.lat.append(r - before[-1])
            self.age.append(start - before[-1])
        self.arrivals.append(r)
        self.modes.append(int(d.signals["Mode"]))
        self.cmd[0], self.cmd[1] = d.signals["AccelRequest"], d.signals["CurvatureRequest"]

    def run(self, cycles: int, timeout: float) -> None:
        t0 = time.monotonic()
        k, objs = 0, self.objects_at(0.0)
        next_t = t0
        cmd_id = self.codec.by_name["GatewayCommand"].frame_id
        sync_id = self.codec.by_name["FreshnessSync"].frame_id
        veh = self.veh
        sent: list[float] = []                       # when each burst of input frames was on the bus
        while len(self.arrivals) < cycles and time.monotonic() - t0 < timeout:
            now = time.monotonic()
            ms = int(now * 1000) & 0xFFFFFFFF
            if k % 2 == 0:
                self.sender.ego(ms, veh.x, veh.y, veh.yaw, veh.v, veh.a, veh.v * veh.kappa, veh.kappa)
                sent.append(time.monotonic())
            if k % 5 == 0:
                objs = self.objects_at(now - t0)
                self.sender.objects(ms, objs)
                sent.append(time.monotonic())
            if k % 10 == 0:
                tr = self.planner.plan(veh, objs, now)
                if tr is not None:
                    self.sender.trajectory(ms, tr)
                    sent.append(time.monotonic())
            del sent[:-64]
            # receive until the next send time (blocking recv: a command is seen when it arrives)
            while True:
                wait = next_t + 0.01 - time.monotonic()
                m = self.bus.recv(timeout=max(wait, 0.0))
                if m is not None and m.arbitration_id == cmd_id:
                    self._command(m, sent)
                elif m is not None and m.arbitration_id == sync_id:
                    try:
                        self.codec.decode(m, 0.0)            # the gateway's freshness value
                    except Exception:  # noqa: BLE001 - checked elsewhere
                        pass
                if m is None or wait <= 0:
                    break
            veh.step(self.cmd[0], self.cmd[1], 0.01, substeps=2)
            k += 1
            next_t += 0.01


def sim_side(args) -> int:
    from hil_sim.transports import bus_for
    from verifier import load_road_map, sample_map_path

    bus = bus_for("udp_multicast", None)
    codec = signing_codecs()[1]
    sim = Sim(load_road_map(sample_map_path("curved_3lane")), bus, codec, args.objects, -3.0)
    sim.kernel_stamps = True                             # udp_multicast stamps frames in the kernel
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:                    # the gateway is up when it sends GatewayStatus
        m = bus.recv(timeout=0.5)
        if m is not None and m.arbitration_id == codec.by_name["FreshnessSync"].frame_id:
            try:
                codec.decode(m, 0.0)
            except Exception:  # noqa: BLE001 - checked elsewhere
                pass
        if m is not None and m.arbitration_id == codec.by_name["GatewayStatus"].frame_id:
            break
    sim.run(args.cycles, args.cycles * 0.05 * 1.5 + 10)
    args.sim_side.write_text(json.dumps({"lat": sim.lat, "arrivals": sim.arrivals, "modes": sim.modes,
                                         "age": sim.age}))
    bus.shutdown()
    return 0


def gateway_side(args) -> int:
    from hil_sim.transports import bus_for

    cfg = Config(map_path="sample:curved_3lane", zenoh=ZenohConfig(enabled=False))
    bus = bus_for("udp_multicast", None)
    gw = Gateway(bus, cfg, codec=signing_codecs()[0])
    realtime_tuning()
    out = Path(f"/tmp/fsgw-bench-sim-{os.getpid()}.json")
    sim = subprocess.Popen([sys.executable, __file__, "--sim-side", str(out), "--cycles", str(args.cycles),
                            "--objects", str(args.objects)], env=dict(os.environ))
    stop = threading.Event()
    th = threading.Thread(target=gw.run, args=(stop,), daemon=True)
    probe = StallProbe().start()
    cpu0 = time.process_time()
    th.start()
    while sim.poll() is None:
        time.sleep(0.5)
    stop.set()
    th.join(2)
    cpu = time.process_time() - cpu0
    stalls = probe.stop()
    gw.close()
    bus.shutdown()
    d = json.loads(out.read_text())
    out.unlink()
    return report(args, cfg, gw, d["lat"], d["arrivals"], d["modes"], cpu,
                  "simulator in its own process (udp_multicast)", d["age"], stalls)


def report(args, cfg, gw, lat, arrivals, modes, cpu, how: str, age=(), stalls=None) -> int:
    n = len(arrivals)
    lat_ms = np.array(lat) * 1e3
    age_ms = np.array(age) * 1e3 if len(age) else np.zeros(1)
    # jitter after start-up: the first cycles run back to back while the first verifications warm up
    gaps = np.diff(np.array(arrivals[STARTUP_CYCLES:])) * 1e3 - cfg.period_s * 1e3
    res = {"cycles": n, "objects": args.objects, "transport": how,
           "latency_ms": {"median": float(np.median(lat_ms)), "p99": float(np.percentile(lat_ms, 99)),
                          "max": float(np.max(lat_ms))},
           "jitter_ms": {"p99": float(np.percentile(np.abs(gaps), 99)), "max": float(np.max(np.abs(gaps)))},
           # of the latency: the last input frame's wait for the cycle to start (inputs are asynchronous
           # to the 20 Hz cycle), and the rest (drain, command, bus)
           "input_wait_ms": {"median": float(np.median(age_ms)), "p99": float(np.percentile(age_ms, 99))},
           "cycle_start_to_command_ms": {"median": float(np.median(lat_ms[:len(age_ms)] - age_ms)) if len(age)
                                         else None,
                                         "p99": float(np.percentile(lat_ms[:len(age_ms)] - age_ms, 99)) if len(age)
                                         else None},
           "deadline_misses": gw.stats.deadline_misses, "budget_exhausted": gw.stats.budget_exhausted,
           "cpu_ms_per_cycle": cpu * 1e3 / max(gw.stats.cycles, 1),
           "verified_cycles": gw.stats.verified, "verifications": gw.stats.verifications,
           "modes": {"STANDSTILL": modes.count(0), "NOMINAL": modes.count(1), "FAILSAFE": modes.count(2)},
           # the discarded late verifications: wall time against the CPU time their thread got
           "late_verifications": [{"cycle": lv.cycle, "wall_ms": round(lv.wall_ms, 1),
                                   "thread_cpu_ms": round(lv.thread_cpu_ms, 1)} for lv in gw.worker.late]}
    if stalls is not None:       # the machine's own stalls meanwhile (bench/stall_probe.py), for the tail
        res["host_stalls"] = stall_counts(stalls)
    print(f"cycles {n} with {args.objects} objects (20 Hz, budget {cfg.budget_s * 1e3:.0f} ms), {how}")
    print(f"latency last input -> GatewayCommand: median {res['latency_ms']['median']:.2f} ms, "
          f"p99 {res['latency_ms']['p99']:.2f} ms, max {res['latency_ms']['max']:.2f} ms")
    if len(age):
        cc = res["cycle_start_to_command_ms"]
        print(f"  of which the last input waits for the cycle: median {res['input_wait_ms']['median']:.2f} ms, "
              f"p99 {res['input_wait_ms']['p99']:.2f} ms; cycle start -> command on the bus: median "
              f"{cc['median']:.2f} ms, p99 {cc['p99']:.2f} ms")
    print(f"cycle jitter: p99 {res['jitter_ms']['p99']:.2f} ms, max {res['jitter_ms']['max']:.2f} ms")
    print(f"deadline misses {res['deadline_misses']} (searches stopped early on the budget, on time: "
          f"{res['budget_exhausted']}), CPU per cycle {res['cpu_ms_per_cycle']:.2f} ms, "
          f"verified {res['verified_cycles']}/{res['verifications']}, modes {res['modes']}")
    if stalls is not None:
        hs = res["host_stalls"]
        print(f"stall probe (another process): {hs['count']} wake-ups > 5 ms late, {hs['over_20ms']} > 20 ms, "
              f"max {hs['max_ms']} ms")
    if args.json:
        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
