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


@dataclass(frozen=True)
class RunOptions:
    """How a scenario is run (``run_scenario``).

    ``gateway``: False runs the control experiment (the planner's trajectory executed directly).
    ``realtime``: paced by the wall clock instead of lock-step. ``config``: the gateway's (its map is the
    scenario's). ``bus_pair`` = (gateway side, simulator side); default: a fresh virtual channel.
    ``record``: keep the trace (positions, modes, trajectories, occupancy) for plots.
    ``external_gateway``: the gateway is another process on the bus (the simulator only exchanges frames).
    ``gw``: reuse a running Gateway (its bus must be the gateway side of ``bus_pair``; it is not closed), with
    ``t_base`` the gateway clock at the start. ``wrap_gateway_bus(bus, clock)``: e.g. a fault injector.
    ``on_gateway(gw)`` once after construction, ``on_cycle(gw, t, command)`` after every gateway cycle (``gw``
    None when the gateway is external: ``command`` is then what the vehicle received).
    ``budget_mode``: how the gateway measures its compute budget (None: modelled in lock-step, so that a run
    is the same on any machine under any load; the wall clock in real time). ``signed``: every frame with its
    SecOC trailer under the simulation keys (a reused ``gw`` must have them: hil_sim.frames.signing_codecs).
    ``verifier(config, clock)``: the gateway's verifier (the gateway's seam; e.g. one that injects faults)."""

    gateway: bool = True
    realtime: bool = False
    config: Config | None = None
    bus_pair: tuple[can.BusABC, can.BusABC] | None = None
    record: bool = False
    external_gateway: bool = False
    gw: Gateway | None = None
    t_base: float = 100.0
    wrap_gateway_bus: Callable[[can.BusABC, Callable[[], float]], can.BusABC] | None = None
    on_gateway: Callable[[Gateway], None] | None = None
    on_cycle: Callable[[Gateway | None, float, tuple], None] | None = None
    budget_mode: BudgetMode | None = None
    signed: bool = True
    verifier: Callable[[Config, Callable[[], float]], Verifier] | None = None


def run_scenario(sc: Scenario, options: RunOptions | None = None, **fields) -> RunResult:
    """Run one scenario closed loop; ``options`` (or its ``fields`` as keywords): see RunOptions."""
    loop = ClosedLoop(sc, options or RunOptions(**fields))
    try:
        return loop.run()
    finally:
        loop.close()


class ClosedLoop:
    """One scenario's simulator (vehicle, traffic, sensor, planner, judge) on a bus with the gateway."""

    def __init__(self, sc: Scenario, opts: RunOptions) -> None:
        self.sc, self.opts = sc, opts
        self.road = sc.road()
        self.veh = _vehicle(sc, self.road)
        self.world = World(self.road, [])
        self.world.agents = build_agents(sc, self.road, self.world)
        self._planner(sc)
        self.cfg = self._config(opts)
        self.codec = self._buses(opts)
        self.clock_now = [opts.t_base]
        self.diag = None
        self.gw = self._gateway(opts)
        gw = self.gw
        self.base = (gw.stats.interventions, gw.stats.deadline_misses, gw.stats.inconsistent) if gw else (0, 0, 0)
        self.sender = InputSender(self.sim_bus, self.codec)
        self.cmd_id = self.codec.by_name["GatewayCommand"].frame_id
        self.sync_id = self.codec.by_name[SYNC_MESSAGE].frame_id
        v = self.cfg.params.vehicle
        self.judge = Judge(v.length, v.width, v.rear_overhang)
        self.monitor = ContractMonitor(self.road, self.cfg.params, v.length, v.rear_overhang, v.width)
        self.cmd = (0, self.cfg.command.hold_accel, 0.0)          # mode, accel, curvature
        self.last_cmd_t = opts.t_base
        self.modes: list[int] = []
        self.cycle_ms: list[float] = []
        self.intended_direct: ActiveTrajectory | None = None
        self.trace = {"t": [], "x": [], "y": [], "yaw": [], "v": [], "a": [], "mode": [], "agents": [],
                      "intended": [], "verified": [], "occupancy": [], "cmd_t": [], "cmd_mode": []}
        self.objects: list = []
        self.failsafe_lanes: list[str] = []

    # ------------------------------------------------------------------ set-up
    def _planner(self, sc: Scenario) -> None:
        pl = dict(sc.planner)
        kind = pl.pop("kind", "nominal")
        seed = int(pl.pop("seed", sc.seed))
        self.silent_after = float(pl.pop("silent_after", np.inf))     # a planner outage from then on
        if "a_range" in pl:
            pl["a_range"] = tuple(pl["a_range"])
        self.planner = (make_planner(kind, self.road, seed=seed, **pl) if kind == "malicious"
                        else make_planner(kind, self.road, **pl))
        declared = sc.sensor.get("declared_range")
        self.sensor = Sensor(range_m=float(sc.sensor.get("range", 120.0)), noise_m=float(sc.sensor.get("noise", 0.0)),
                             drop_prob=float(sc.sensor.get("drop", 0.0)), seed=seed,
                             declared_range_m=None if declared is None else float(declared))

    def _config(self, opts: RunOptions) -> Config:
        cfg = opts.config or Config(zenoh=ZenohConfig(enabled=False))
        mode = opts.budget_mode or (BudgetMode.WALL_CLOCK if opts.realtime else BudgetMode.MODELLED)
        return replace(cfg, map_path=str(self.sc.map_ref), budget_mode=mode)

    def _buses(self, opts: RunOptions) -> Codec:
        """The two sides of the bus (a fresh virtual channel unless given); the simulator side's codec."""
        self.gw_codec, codec = signing_codecs() if opts.signed else (Codec(), Codec())
        self.own_buses = opts.bus_pair is None
        if self.own_buses:
            ch = f"hil-{next(_chan)}"
            self.gw_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
            self.sim_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
        else:
            self.gw_bus, self.sim_bus = opts.bus_pair
        return codec

    def _gateway(self, opts: RunOptions) -> Gateway | None:
        """The gateway under test: a reused one, a new one in this process, or None (external or none)."""
        if opts.wrap_gateway_bus is not None:
            self.gw_bus = opts.wrap_gateway_bus(self.gw_bus, lambda: self.clock_now[0])
        gw = opts.gw
        if gw is not None:
            gw.clock = lambda: self.clock_now[0]
            gw.tx.resync()                      # this run's vehicle has not seen the gateway's freshness value
        elif opts.gateway and not opts.external_gateway:
            gw = self._new_gateway(opts)
        if gw is not None and opts.on_gateway is not None:
            opts.on_gateway(gw)
        return gw

    def _new_gateway(self, opts: RunOptions) -> Gateway:
        cfg = self.cfg
        if cfg.zenoh.enabled:                   # diagnostics over Zenoh, as the service publishes them
            self.diag = Diagnostics(cfg.vehicle_id, cfg.zenoh, road=self.road)
            self.diag.start()
            self.diag.ready.wait(5.0)
        clock = lambda: self.clock_now[0]              # noqa: E731
        return Gateway(self.gw_bus, cfg, codec=self.gw_codec, clock=clock,
                       diagnostics=self.diag.publish if self.diag is not None else None,
                       verifier=opts.verifier(cfg, clock) if opts.verifier is not None else None)

    # ------------------------------------------------------------------ the loop
    def run(self) -> RunResult:
        steps = int(round(self.sc.duration / SIM_DT))
        gw_every = max(1, int(round(self.cfg.period_s / SIM_DT)))
        wall0 = time.perf_counter()
        for k in range(steps):
            t = k * SIM_DT
            now = self.opts.t_base + t
            self.clock_now[0] = now
            self._send_inputs(k, t, now)
            if k % gw_every == 0:
                self._cycle(t, now)
            self._advance(k)
            if self.opts.realtime:
                lag = (k + 1) * SIM_DT - (time.perf_counter() - wall0)
                if lag > 0:
                    time.sleep(lag)
        if self.modes and self.modes[-1] == int(Mode.FAILSAFE):
            self.failsafe_lanes.append(_lane_of(self.road, self.veh))   # still in the fail-safe at the end
        return self._result()

    def _send_inputs(self, k: int, t: float, now: float) -> None:
        """EgoState at 50 Hz, the object list at 20 Hz, the planner's trajectory at 10 Hz."""
        veh, sender = self.veh, self.sender
        ms = int(now * 1000) & 0xFFFFFFFF
        self.world.ego_state = (veh.x, veh.y, veh.yaw, veh.v)
        if k % 2 == 0:
            sender.ego(ms, veh.x, veh.y, veh.yaw, veh.v, veh.a, veh.v * veh.kappa, veh.kappa)
        if k % 5 == 0:
            self.objects = self.sensor.detect(veh, self.world.present())
            sender.objects(ms, self.objects, self.sensor.declared_range)
        if k % 10 == 0:
            traj = self.planner.plan(veh, self.objects, now) if t < self.silent_after else None
            if traj is not None:
                sender.trajectory(ms, traj)
                if not self.opts.gateway:
                    self.intended_direct = ActiveTrajectory(traj=traj, failsafe_start=len(traj),
                                                            traj_id=sender.traj_id, adopted_at=now)
                if self.opts.record:
                    self.trace["intended"].append((t, traj.x.copy(), traj.y.copy()))

    def _cycle(self, t: float, now: float) -> None:
        """A gateway period: the gateway's cycle (if in this process) and the command the vehicle takes."""
        gw = self.gw
        if gw is not None:
            gw.step(now)
            self._trace_cycle(t)
        if self.opts.gateway:
            self._read_commands(t, now)
            if now - self.last_cmd_t > VEHICLE_CMD_TIMEOUT_S:     # the vehicle's own watchdog: no command
                self.cmd = (0, VEHICLE_TIMEOUT_BRAKE, 0.0)
            if self.opts.on_cycle is not None:
                self.opts.on_cycle(gw, now, self.cmd)
        else:
            veh = self.veh
            c = sample_command(self.intended_direct, now, (veh.x, veh.y, veh.yaw, veh.v), self.cfg.command_law())
            self.cmd = (int(c.mode), c.accel, c.curvature)
        if self.modes and self.modes[-1] == int(Mode.FAILSAFE) and self.cmd[0] != int(Mode.FAILSAFE):
            self.failsafe_lanes.append(_lane_of(self.road, self.veh))
        self.modes.append(self.cmd[0])

    def _trace_cycle(self, t: float) -> None:
        rec = self.gw.last_record
        if rec is None:
            return
        self.cycle_ms.append(rec.cycle_ms)
        a = self.gw.active
        if self.opts.record and rec.adopted and a is not None:
            self.trace["verified"].append((t, a.traj.x.copy(), a.traj.y.copy(), a.failsafe_start))
            self.trace["occupancy"].append((t, _occupancy_at(self.gw.verifier, a.failsafe_start)))

    def _read_commands(self, t: float, now: float) -> None:
        """The gateway's frames on the simulator side: its freshness syncs and its latest GatewayCommand."""
        codec = self.codec
        while (m := self.sim_bus.recv(timeout=0.0)) is not None:
            if m.arbitration_id == self.sync_id:
                try:
                    codec.decode(m, now)                      # the gateway's freshness value
                except Exception:  # noqa: BLE001 - a bad sync is ignored
                    pass
            elif m.arbitration_id == self.cmd_id:
                try:
                    d = codec.decode(m, now)
                except Exception:  # noqa: BLE001 - a corrupt command is ignored (keep the last)
                    continue
                s = d.signals
                self.cmd = (int(s["Mode"]), s["AccelRequest"], s["CurvatureRequest"])
                self.last_cmd_t = now
                if self.opts.record:
                    self.trace["cmd_t"].append(t)
                    self.trace["cmd_mode"].append(self.cmd[0])

    def _advance(self, k: int) -> None:
        """The vehicle and the traffic one step on, observed by the contract monitor and the judge."""
        veh, world, cmd = self.veh, self.world, self.cmd
        veh.step(cmd[1], cmd[2], SIM_DT, substeps=2)
        world.step(SIM_DT)
        t_next = (k + 1) * SIM_DT                             # the time of the states just stepped to
        self.monitor.observe(t_next, veh, world.present())
        hits = len(self.judge.collided_with)
        self.judge.check(t_next, veh, world.present())
        for c in self.judge.collided_with[hits:]:
            self.monitor.collided(t_next, c["obj_id"])
        if self.opts.record and k % 5 == 0:
            tr = self.trace
            tr["t"].append(t_next)
            for key, val in (("x", veh.x), ("y", veh.y), ("yaw", veh.yaw), ("v", veh.v), ("a", veh.a),
                             ("mode", cmd[0])):
                tr[key].append(val)
            tr["agents"].append([(a.x, a.y, a.yaw, a.length, a.width) for a in world.present()])

    # ------------------------------------------------------------------ the outcome
    def _result(self) -> RunResult:
        m = self.judge.metrics()
        violations = [f"agent {b.obj_id}: {b}" for b in self.monitor.breaches]
        for c in m["collided_with"]:
            c["broke"] = [str(b) for b in self.monitor.broken(c["obj_id"], until=c["t"])]
        modes = np.array(self.modes)
        gw, (base_int, base_miss, base_inc) = self.gw, self.base
        if gw is not None:
            interventions = gw.stats.interventions - base_int
        else:
            interventions = int(np.sum((modes[1:] == int(Mode.FAILSAFE)) & (modes[:-1] == int(Mode.NOMINAL))))
        veh, cms = self.veh, self.cycle_ms
        return RunResult(
            name=self.sc.name, gateway=self.opts.gateway, collision=m["collision"], assumptions_kept=not violations,
            collided_with=m["collided_with"], interventions=int(interventions),
            time_failsafe_s=float(np.sum(modes == int(Mode.FAILSAFE)) * self.cfg.period_s) if len(modes) else 0.0,
            min_distance=m["min_distance"], max_decel=m["max_decel"], max_accel=m["max_accel"],
            max_lat_acc=m["max_lat_acc"], max_jerk=m["max_jerk"],
            cycle_ms_median=float(np.median(cms)) if cms else None,
            cycle_ms_p99=float(np.percentile(cms, 99)) if cms else None,
            deadline_misses=gw.stats.deadline_misses - base_miss if gw is not None else 0,
            final={"x": veh.x, "y": veh.y, "v": veh.v, "yaw": veh.yaw, "lane": _lane_of(self.road, veh)},
            violations=violations, failsafe_lanes=self.failsafe_lanes,
            inconsistent=gw.stats.inconsistent - base_inc if gw is not None else 0,
            ego_fault=any(not c["broke"] for c in m["collided_with"]),
            illegal_cut_ins=len(self.monitor.cut_ins()), trace=self.trace,
            nominal_share=float(np.mean(modes == int(Mode.NOMINAL))) if len(modes) else 0.0,
            cut_ins=len(self.monitor.entries))

    def close(self) -> None:
        """The gateway (unless reused), the diagnostics and the buses this loop opened."""
        if self.gw is not None and self.opts.gw is None:
            self.gw.close()
        if self.diag is not None:
            self.diag.stop(1.0)
        if self.own_buses:
            self.gw_bus.shutdown()
            self.sim_bus.shutdown()


def _vehicle(sc: Scenario, road) -> VehicleModel:
    """The ego at its start on its lane."""
    lane = road.lanes[sc.ego["lane"]]
    s0 = float(sc.ego["s"])
    x, y = lane.frame.to_cartesian(s0, float(sc.ego.get("d", 0.0)))
    return VehicleModel(float(x), float(y), float(lane.frame.heading_at(s0)), float(sc.ego["v"]))
