"""The closed loop: simulator (vehicle, traffic, sensor, planner) <-> CAN <-> gateway.

Lock-step (default, in-process virtual bus): the simulation advances 10 ms at a time and the gateway's
cycle is stepped at its period on the simulation clock, faster than real time. Real time
(``realtime=True``): the same loop paced by the wall clock. ``gateway=False`` is the control
experiment: the planner's trajectory is executed directly (the same tracking controller).
"""

from __future__ import annotations

import itertools
import time
from typing import Callable
from dataclasses import dataclass, field, replace

import can
import numpy as np

from gateway.app import Gateway
from gateway.codec import Codec
from gateway.command import ActiveTrajectory, Mode, sample_command
from gateway.config import BudgetMode, Config, ZenohConfig
from gateway.diagnostics import Diagnostics
from gateway.secoc import SYNC_MESSAGE
from verifier import Verifier

from .frames import InputSender, signing_codecs
from .contract import ContractMonitor
from .judge import Judge
from .planners import make_planner
from .scenario import Scenario, build_agents
from .sensors import Sensor
from .traffic import World
from .vehicle import VehicleModel

SIM_DT = 0.01
_chan = itertools.count()


def _occupancy_at(verifier, k: int) -> list:
    """The verifier's occupancy boxes of interval k (the time-to-react) as map-frame polygons, for plots."""
    occ, route = verifier.last_occupancy, verifier.last_route
    if occ is None or route is None:
        return []
    polys = []
    for s_lo, s_hi, d_lo, d_hi in occ.at(min(k, occ.steps - 1)):
        ss = np.linspace(s_lo, s_hi, 8)
        ring_s = np.r_[ss, ss[::-1]]
        ring_d = np.r_[np.full(8, d_lo), np.full(8, d_hi)]
        x, y = route.frame.to_cartesian(ring_s, ring_d)
        polys.append(np.c_[x, y])
    return polys


@dataclass
class RunResult:
    name: str
    gateway: bool
    collision: bool
    assumptions_kept: bool
    collided_with: list
    interventions: int
    time_failsafe_s: float
    min_distance: float | None
    max_decel: float
    max_accel: float
    max_lat_acc: float
    max_jerk: float
    cycle_ms_median: float | None
    cycle_ms_p99: float | None
    deadline_misses: int
    final: dict
    violations: list
    failsafe_lanes: list = field(default_factory=list)   # the lane where each fail-safe manoeuvre ended
    inconsistent: int = 0                # verified trajectories the gateway's independent check refused
    ego_fault: bool = False              # a collision with a road user that had kept every assumption
    illegal_cut_ins: int = 0             # lane changes into the ego's lane closer than rule 2 allows
    trace: dict = field(default_factory=dict, repr=False)
    nominal_share: float = 0.0           # the share of cycles whose command was in NOMINAL
    cut_ins: int = 0                     # lane changes into the ego's lane ahead of its rear, legal or not

    def row(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "trace"}
        return d


def _lane_of(road, veh) -> str:
    """The lane holding the ego's reference point ("off-road" outside every lane)."""
    return (road.locate(veh.x, veh.y) or [("off-road",)])[0][0]


VEHICLE_CMD_TIMEOUT_S = 0.25    # the simulated vehicle brakes on its own without a GatewayCommand this long
VEHICLE_TIMEOUT_BRAKE = -6.0


def diagnostics_config(listen: list[str] | None, vehicle_id: str = "sim", connect: list[str] | None = None) -> Config:
    """A default Config whose gateway publishes diagnostics on ``listen`` (None: Zenoh off)."""
    if not listen and not connect:
        return Config(zenoh=ZenohConfig(enabled=False))
    return Config(vehicle_id=vehicle_id, zenoh=ZenohConfig(True, tuple(listen or ()), tuple(connect or ()), 256))


def run_scenario(sc: Scenario, gateway: bool = True, realtime: bool = False, config: Config | None = None,
                 bus_pair: tuple[can.BusABC, can.BusABC] | None = None, record: bool = False,
                 external_gateway: bool = False, gw: Gateway | None = None, t_base: float = 100.0,
                 wrap_gateway_bus: Callable[[can.BusABC, Callable[[], float]], can.BusABC] | None = None,
                 on_gateway: Callable[[Gateway], None] | None = None,
                 on_cycle: Callable[[Gateway | None, float, tuple], None] | None = None,
                 budget_mode: BudgetMode | None = None, signed: bool = True,
                 verifier: Callable[[Config, Callable[[], float]], Verifier] | None = None) -> RunResult:
    """Run one scenario. ``bus_pair`` = (gateway side, simulator side); default: a fresh virtual channel.
    ``external_gateway``: the gateway is another process on the bus (the simulator only exchanges frames).
    ``gw``: reuse a running Gateway (its bus must be the gateway side of ``bus_pair``; it is not closed), with
    ``t_base`` the gateway clock at the start. ``wrap_gateway_bus(bus, clock)``: e.g. a fault injector.
    ``on_gateway(gw)`` once after construction, ``on_cycle(gw, t, command)`` after every gateway cycle (``gw``
    None when the gateway is external: ``command`` is then what the vehicle received).
    ``budget_mode``: how the gateway measures its compute budget (None: modelled in lock-step, so that a run
    is the same on any machine under any load; the wall clock in real time). ``signed``: every frame with its
    SecOC trailer under the simulation keys (a reused ``gw`` must have them: hil_sim.frames.signing_codecs).
    ``verifier(config, clock)``: the gateway's verifier (the gateway's seam; e.g. one that injects faults)."""
    road = sc.road()
    ego_lane = road.lanes[sc.ego["lane"]]
    s0 = float(sc.ego["s"])
    x, y = ego_lane.frame.to_cartesian(s0, float(sc.ego.get("d", 0.0)))
    veh = VehicleModel(float(x), float(y), float(ego_lane.frame.heading_at(s0)), float(sc.ego["v"]))
    world = World(road, [])
    world.agents = build_agents(sc, road, world)
    pl = dict(sc.planner)
    kind = pl.pop("kind", "nominal")
    seed = int(pl.pop("seed", sc.seed))
    silent_after = float(pl.pop("silent_after", np.inf))     # a planner outage from then on
    if "a_range" in pl:
        pl["a_range"] = tuple(pl["a_range"])
    planner = make_planner(kind, road, seed=seed, **pl) if kind == "malicious" else make_planner(kind, road, **pl)
    declared = sc.sensor.get("declared_range")
    sensor = Sensor(range_m=float(sc.sensor.get("range", 120.0)), noise_m=float(sc.sensor.get("noise", 0.0)),
                    drop_prob=float(sc.sensor.get("drop", 0.0)), seed=seed,
                    declared_range_m=None if declared is None else float(declared))
    cfg = config or Config(zenoh=ZenohConfig(enabled=False))
    mode = budget_mode or (BudgetMode.WALL_CLOCK if realtime else BudgetMode.MODELLED)
    cfg = replace(cfg, map_path=str(sc.map_ref), budget_mode=mode)
    gw_codec, codec = signing_codecs() if signed else (Codec(), Codec())
    own = bus_pair is None
    if own:
        ch = f"hil-{next(_chan)}"
        gw_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
        sim_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    else:
        gw_bus, sim_bus = bus_pair
    clock_now = [t_base]
    reused = gw is not None
    diag = None
    if wrap_gateway_bus is not None:
        gw_bus = wrap_gateway_bus(gw_bus, lambda: clock_now[0])
    if gw is not None:
        gw.clock = lambda: clock_now[0]
        gw.tx.resync()                          # this run's vehicle has not seen the gateway's freshness value
    elif gateway and not external_gateway:
        if cfg.zenoh.enabled:                  # diagnostics over Zenoh, as the service publishes them
            diag = Diagnostics(cfg.vehicle_id, cfg.zenoh, road=road)
            diag.start()
            diag.ready.wait(5.0)
        clock = lambda: clock_now[0]              # noqa: E731
        gw = Gateway(gw_bus, cfg, codec=gw_codec, clock=clock, diagnostics=diag.publish if diag is not None else None,
                     verifier=verifier(cfg, clock) if verifier is not None else None)
    if gw is not None and on_gateway is not None:
        on_gateway(gw)
    base_int, base_miss, base_inc = ((gw.stats.interventions, gw.stats.deadline_misses, gw.stats.inconsistent)
                                     if gw is not None else (0, 0, 0))
    sender = InputSender(sim_bus, codec)
    cmd_id, sync_id = codec.by_name["GatewayCommand"].frame_id, codec.by_name[SYNC_MESSAGE].frame_id
    judge = Judge(cfg.params.vehicle.length, cfg.params.vehicle.width, cfg.params.vehicle.rear_overhang)
    monitor = ContractMonitor(road, cfg.params, cfg.params.vehicle.length, cfg.params.vehicle.rear_overhang,
                              cfg.params.vehicle.width)
    cmd = (0, cfg.command.hold_accel, 0.0)          # mode, accel, curvature
    last_cmd_t = t_base
    modes, cycle_ms, intended_direct = [], [], None
    trace = {"t": [], "x": [], "y": [], "yaw": [], "v": [], "a": [], "mode": [], "agents": [], "intended": [],
             "verified": [], "occupancy": [], "cmd_t": [], "cmd_mode": []}
    steps = int(round(sc.duration / SIM_DT))
    gw_every = max(1, int(round(cfg.period_s / SIM_DT)))
    objects = []
    failsafe_lanes: list[str] = []
    wall0 = time.perf_counter()
    for k in range(steps):
        t = k * SIM_DT
        now = t_base + t
        clock_now[0] = now
        ms = int(now * 1000) & 0xFFFFFFFF
        world.ego_state = (veh.x, veh.y, veh.yaw, veh.v)
        if k % 2 == 0:
            sender.ego(ms, veh.x, veh.y, veh.yaw, veh.v, veh.a, veh.v * veh.kappa, veh.kappa)
        if k % 5 == 0:
            objects = sensor.detect(veh, world.present())
            sender.objects(ms, objects, sensor.declared_range)
        if k % 10 == 0:
            traj = planner.plan(veh, objects, now) if t < silent_after else None
            if traj is not None:
                sender.trajectory(ms, traj)
                if not gateway:
                    intended_direct = ActiveTrajectory(traj, len(traj), sender.traj_id, now)
                if record:
                    trace["intended"].append((t, traj.x.copy(), traj.y.copy()))
        if k % gw_every == 0:
            if gw is not None:
                gw.step(now)
                if gw.last_record is not None:
                    cycle_ms.append(gw.last_record.cycle_ms)
                    if record and gw.last_record.adopted and gw.active is not None:
                        a = gw.active
                        trace["verified"].append((t, a.traj.x.copy(), a.traj.y.copy(), a.failsafe_start))
                        trace["occupancy"].append((t, _occupancy_at(gw.verifier, a.failsafe_start)))
            if gateway:
                while True:
                    m = sim_bus.recv(timeout=0.0)
                    if m is None:
                        break
                    if m.arbitration_id == sync_id:
                        try:
                            codec.decode(m, now)                      # the gateway's freshness value
                        except Exception:  # noqa: BLE001 - a bad sync is ignored
                            pass
                    elif m.arbitration_id == cmd_id:
                        try:
                            d = codec.decode(m, now)
                        except Exception:  # noqa: BLE001 - a corrupt command is ignored (keep the last)
                            continue
                        s = d.signals
                        cmd = (int(s["Mode"]), s["AccelRequest"], s["CurvatureRequest"])
                        last_cmd_t = now
                        if record:
                            trace["cmd_t"].append(t)
                            trace["cmd_mode"].append(cmd[0])
                if now - last_cmd_t > VEHICLE_CMD_TIMEOUT_S:     # the vehicle's own watchdog: no command
                    cmd = (0, VEHICLE_TIMEOUT_BRAKE, 0.0)
                if on_cycle is not None:
                    on_cycle(gw, now, cmd)
            else:
                c = sample_command(intended_direct, now, (veh.x, veh.y, veh.yaw, veh.v), cfg.command_law())
                cmd = (int(c.mode), c.accel, c.curvature)
            if modes and modes[-1] == int(Mode.FAILSAFE) and cmd[0] != int(Mode.FAILSAFE):
                failsafe_lanes.append(_lane_of(road, veh))
            modes.append(cmd[0])
        veh.step(cmd[1], cmd[2], SIM_DT, substeps=2)
        world.step(SIM_DT)
        t_next = (k + 1) * SIM_DT                             # the time of the states just stepped to
        monitor.observe(t_next, veh, world.present())
        judge.check(t_next, veh, world.present())
        if record and k % 5 == 0:
            trace["t"].append(t_next)
            for key, val in (("x", veh.x), ("y", veh.y), ("yaw", veh.yaw), ("v", veh.v), ("a", veh.a),
                             ("mode", cmd[0])):
                trace[key].append(val)
            trace["agents"].append([(a.x, a.y, a.yaw, a.length, a.width) for a in world.present()])
        if realtime:
            lag = (k + 1) * SIM_DT - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)
    if modes and modes[-1] == int(Mode.FAILSAFE):
        failsafe_lanes.append(_lane_of(road, veh))            # still in the fail-safe at the end
    m = judge.metrics()
    violations = [f"agent {b.obj_id}: {b}" for b in monitor.breaches]
    for c in m["collided_with"]:
        c["broke"] = [str(b) for b in monitor.broken(c["obj_id"], until=c["t"])]
    modes_arr = np.array(modes)
    interventions = gw.stats.interventions - base_int if gw is not None else int(
        np.sum((modes_arr[1:] == int(Mode.FAILSAFE)) & (modes_arr[:-1] == int(Mode.NOMINAL)))) if len(modes) else 0
    if gw is not None and not reused:
        gw.close()
    if diag is not None:
        diag.stop(1.0)
    if own:
        gw_bus.shutdown()
        sim_bus.shutdown()

    return RunResult(sc.name, gateway, m["collision"], not violations, m["collided_with"], int(interventions),
                     float(np.sum(modes_arr == int(Mode.FAILSAFE)) * cfg.period_s) if len(modes) else 0.0,
                     m["min_distance"], m["max_decel"], m["max_accel"], m["max_lat_acc"], m["max_jerk"],
                     float(np.median(cycle_ms)) if cycle_ms else None,
                     float(np.percentile(cycle_ms, 99)) if cycle_ms else None,
                     gw.stats.deadline_misses - base_miss if gw is not None else 0,
                     {"x": veh.x, "y": veh.y, "v": veh.v, "yaw": veh.yaw,
                      "lane": _lane_of(road, veh)},
                     violations, failsafe_lanes, gw.stats.inconsistent - base_inc if gw is not None else 0,
                     any(not c["broke"] for c in m["collided_with"]), len(monitor.cut_ins()), trace,
                     nominal_share=float(np.mean(modes_arr == int(Mode.NOMINAL))) if len(modes) else 0.0,
                     cut_ins=len(monitor.entries))
