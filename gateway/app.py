"""The gateway on a given python-can Bus: receive checks, assembly, the fixed-period cycle with a compute
budget, command output, status, and a non-blocking tap for diagnostics.

    from gateway.app import Gateway
    gw = Gateway(bus, config)          # any python-can BusABC (virtual, socketcan, udp_multicast)
    gw.run(stop_event)                 # or gw.step(now) per cycle, for lock-step simulation

One cycle: drain the bus -> validated snapshot -> verify (budgeted, in a worker thread) -> adopt or keep
the verified trajectory -> GatewayCommand sampled from it (and VerifiedTraj*, GatewayStatus).
"""

from __future__ import annotations

import concurrent.futures as cf
import enum
import logging
import gc
import math
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Callable

import can
import numpy as np

from verifier import EgoState, Failure, ObjClass, Obstacle, Scene, Trajectory, Verdict, Verifier
from verifier.budget import ModelledBudget

from . import scenes
from .independent import IndependentCheck
from .assembly import Assembled, Assembler
from .codec import Check, Codec, DecodeError, Decoded
from .command import ActiveTrajectory, Command, Mode, sample_command
from .config import BudgetMode, Config
from .freshness import Freshness
from .rx import RxState
from .schedule import CycleScheduler
from .secoc import SYNC_MESSAGE
from .tx import Transmitter

log = logging.getLogger("fsgw")


class Fault(enum.IntFlag):
    EGO_STALE = 1
    OBJECTS_STALE = 2
    TRAJ_STALE = 4
    E2E_ERROR = 8
    RANGE_ERROR = 16
    DEADLINE_MISS = 32
    SOLVER_FAILURE = 64
    BUS_ERROR = 128
    TX_CONFLICT = 256
    VERIFIER_INCONSISTENT = 512     # a verified trajectory failed the independent check: not adopted
    CLOCK_JUMP = 1024               # an input's sender timestamps left its clock (rejected until confirmed)
    EGO_IMPLAUSIBLE = 2048          # an EgoState the vehicle cannot have reached since the last one: rejected
    AUTH_ERROR = 4096               # a frame whose SecOC MAC or freshness value does not verify: rejected


# the fault a frame failing a receive check raises (the other checks only count it)
CHECK_FAULTS: dict[Check, Fault] = {Check.CRC: Fault.E2E_ERROR, Check.DLC: Fault.E2E_ERROR,
                                    Check.FORMAT: Fault.E2E_ERROR, Check.RANGE: Fault.RANGE_ERROR,
                                    Check.AUTH: Fault.AUTH_ERROR}


class State(enum.IntEnum):
    STARTING = 0
    RUNNING = 1
    DEGRADED = 2
    FAULT = 3


PRE_COMMAND_FRAMES = 256  # lock-step: frames read before the command (a cycle's own inputs are < 200); the
                          # rest after it, so that a flood delays the verification, never the command
MAX_DRAIN_FRAMES = 10000  # per cycle
FAULT_HOLD_S = 1.0        # an event fault (E2E, range, deadline, bus, conflict) stays raised this long
VERIFY_RESERVE_S = 0.005  # of the compute budget, kept back: the verdict hand-over and the overrun of the
                          # step in progress when the budget runs out (a QP polish, the checks after it)


@dataclass(frozen=True)
class DeadlineBudget:
    """The verifier's compute budget (verifier.ComputeBudget): seconds left until ``deadline``
    (time.perf_counter). The verifier stops its search there and returns the best result so far."""

    deadline: float

    def remaining(self) -> float:
        return self.deadline - time.perf_counter()


@dataclass
class CycleRecord:
    """What one cycle did; the diagnostics tap gets a copy, nothing else."""

    cycle: int
    t: float
    mode: str
    verdict: str
    reason: str
    time_to_react: float
    traj_id: int
    faults: list[str]
    stages_ms: dict
    cycle_ms: float
    input_age_ms: dict
    adopted: bool = False
    ego: dict | None = None           # x, y, yaw, v of the latest valid ego state (map frame)
    budget_ms: float = float("nan")
    command_ms: float = float("nan")  # cycle start -> GatewayCommand sent (the command goes out first)


@dataclass(frozen=True)
class LateVerification:
    """A verification that missed its budget: its wall time against the CPU time its thread got. A thread
    that did not get the CPU (preempted, or its vCPU stolen by the host) shows wall >> CPU; a thread that
    ran slowly shows both high."""

    cycle: int
    wall_ms: float
    thread_cpu_ms: float
    stages_ms: dict


@dataclass
class Stats:
    cycles: int = 0
    deadline_misses: int = 0
    budget_exhausted: int = 0      # verifications whose search stopped early on the budget (on time)
    interventions: int = 0
    verifications: int = 0
    verified: int = 0
    rejected: Counter = field(default_factory=Counter)
    frames: int = 0
    cycle_errors: int = 0          # cycles that raised (Gateway.run with keep_going: logged, loop goes on)
    inconsistent: int = 0          # verified trajectories the independent check refused


GC_FULL_EVERY = 600       # cycles between the full collections a cycle runs after its work (30 s at 20 Hz)


def realtime_tuning() -> None:
    """What the service does once after start-up for a steadier cycle: collect, freeze every object alive
    so far (the map, lane tables, QP set-ups) out of the cyclic GC, and turn the automatic collector off:
    each cycle collects after its command and frames are out (``Gateway.collect_garbage``). An automatic
    full collection could land inside a verification: one took 35 ms in a 3,120-cycle soak probe (the
    short GIL switch interval is set by Gateway itself)."""
    gc.collect()
    gc.freeze()
    gc.disable()


class Gateway:
    """The gateway process logic on one bus (I/O and time live here, not in the verifier)."""

    def __init__(self, bus: can.BusABC, config: Config, codec: Codec | None = None,
                 verifier: Verifier | None = None, clock: Callable[[], float] = time.monotonic,
                 diagnostics: Callable[[str, dict], None] | None = None,
                 watchdog: Callable[[], None] | None = None,
                 bus_factory: Callable[[], can.BusABC] | None = None) -> None:
        self.cfg = config
        self.bus = bus
        self.bus_factory = bus_factory
        self.codec = codec or Codec(secoc=config.secoc.gateway())
        self.verifier = verifier or Verifier(config.road_map(), config.params)
        self.verifier.prepare()                       # routes and lane tables before the first cycle
        self.clock = clock
        self.diag = diagnostics
        self.watchdog = watchdog
        self.tx = Transmitter(bus, self.codec)
        c = config
        self.rx = {"EgoState": RxState("EgoState", c.ego_timeout_s),
                   "ObjectListHeader": RxState("ObjectListHeader", c.objects_timeout_s),
                   "ObjectData": RxState("ObjectData", c.objects_timeout_s),
                   "IntendedTrajHeader": RxState("IntendedTrajHeader", c.traj_timeout_s),
                   "IntendedTrajPoint": RxState("IntendedTrajPoint", c.traj_timeout_s)}
        self.objects_asm = Assembler("ListId", "NumObjects", "ObjIndex")
        self.traj_asm = Assembler("TrajId", "NumPoints", "PointIndex")
        self.ego: Decoded | None = None
        self.objects: Assembled | None = None
        self.intended: Assembled | None = None
        self.active: ActiveTrajectory | None = None
        self.last_mode = Mode.STANDSTILL
        self.stats = Stats()
        self.fault_until: dict[Fault, float] = {}
        self.pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="fsgw-verify")
        self.pending: cf.Future | None = None
        self.late: deque[LateVerification] = deque(maxlen=64)     # the latest discarded late results
        self._pending_cycle = 0
        self._last_status = -math.inf
        self._last_diag_status = -math.inf
        self._last_verified_intended = -1
        self.started = clock()
        self.last_record: CycleRecord | None = None
        self._traj_cache: tuple | None = None
        self.law = config.command_law()
        self.independent = IndependentCheck(self.verifier.road, config.params) if config.adoption.check else None
        # the receive state (checks, assembly, faults, counters) is shared with the receiver thread, if one
        # runs (start_receiver); a cycle holds the lock except while it waits for the verifier
        self.lock = threading.RLock()
        self.scheduler = CycleScheduler(config.period_s, clock(), config.align_offset_s,
                                        align=config.align_to_objects)
        self._rx_thread: threading.Thread | None = None
        self._rx_stop = threading.Event()
        if sys.getswitchinterval() > 0.001:
            sys.setswitchinterval(0.001)          # the control loop must get the GIL back quickly
        self.flushed = self._flush_backlog()

    def _flush_backlog(self) -> int:
        """Discard frames queued while starting up (the map and lane tables take a while): their age is
        unknown, so the first cycle only sees frames that arrived after start-up."""
        n = 0
        try:
            while n < 100000 and self.bus.recv(timeout=0.0) is not None:
                n += 1
        except (can.CanError, OSError, ValueError):
            pass
        if n:
            log.info("discarded %d frames queued during start-up", n)
        return n

    # ------------------------------------------------------------------ faults
    def _fresh(self, st: RxState, d: Decoded, now: float) -> bool:
        """The frame's sender timestamp fits its sender's clock (held-back frames and clock jumps rejected,
        a confirmed new clock flagged)."""
        verdict = st.check_delay(d.signals["TimestampMs"], now, self.cfg.max_delay_s)
        if verdict is Freshness.LATE:
            self.stats.rejected["late"] += 1
            self.raise_fault(Fault.E2E_ERROR, now)
        elif verdict is Freshness.JUMP:
            self.stats.rejected["clock_jump"] += 1
            self.raise_fault(Fault.CLOCK_JUMP, now)
        elif verdict is Freshness.RESYNC:
            self.raise_fault(Fault.CLOCK_JUMP, now)
            log.warning("%s: the sender's clock jumped; following its new clock", d.name)
        return verdict in (Freshness.FRESH, Freshness.RESYNC)

    def _implausible(self, d: Decoded, now: float) -> bool:
        """An EgoState the vehicle cannot have reached since the last accepted one (gateway/plausibility.py):
        rejected, counted and flagged."""
        if self.ego is None or now - self.ego.arrival > self.cfg.plausibility.reanchor_after:
            return False
        why = self.cfg.plausibility.implausible_frame(self.ego.signals, d.signals)
        if why is None:
            return False
        self.stats.rejected["implausible"] += 1
        self.raise_fault(Fault.EGO_IMPLAUSIBLE, now)
        log.warning("EgoState rejected as implausible: %s", why)
        return True

    def raise_fault(self, f: Fault, now: float, hold: float = FAULT_HOLD_S) -> None:
        self.fault_until[f] = max(self.fault_until.get(f, -math.inf), now + hold)

    def faults(self, now: float) -> Fault:
        out = Fault(0)
        for f, until in self.fault_until.items():
            if until >= now:
                out |= f
        if self.rx["EgoState"].stale(now):
            out |= Fault.EGO_STALE
        if self.objects is None or now - self.objects.header.arrival > self.cfg.objects_timeout_s or \
                self.rx["ObjectListHeader"].invalid or self.rx["ObjectData"].invalid:
            out |= Fault.OBJECTS_STALE
        if self.intended is None or now - self.intended.header.arrival > self.cfg.traj_timeout_s or \
                self.rx["IntendedTrajHeader"].invalid or self.rx["IntendedTrajPoint"].invalid:
            out |= Fault.TRAJ_STALE
        return out

    # ------------------------------------------------------------------ receive
    def start_receiver(self) -> None:
        """Check and assemble frames on a thread of their own as they arrive (real-time use). A cycle then
        finds its inputs decoded already and only takes the snapshot, so its command follows the last
        input by the time to the cycle start, not by the decoding of a whole period's backlog. Frames
        keep their order: with the receiver running, a cycle does not read the bus itself."""
        if self._rx_thread is not None:
            return
        self._rx_stop.clear()
        self._rx_thread = threading.Thread(target=self._rx_loop, name="fsgw-rx", daemon=True)
        self._rx_thread.start()

    def _rx_loop(self) -> None:
        while not self._rx_stop.is_set():
            bus = self.bus
            try:
                msg = bus.recv(timeout=0.05)
            except (can.CanError, OSError, ValueError) as exc:
                with self.lock:
                    if bus is self.bus:                   # not reopened meanwhile
                        self._receive_failed(exc, self.clock())
                self._rx_stop.wait(0.05)                  # a dead interface: retry at 20 Hz, not in a spin
                continue
            if msg is None:
                continue
            with self.lock:
                self.stats.frames += 1
                self.on_frame(msg, self.clock())

    def stop_receiver(self) -> None:
        th, self._rx_thread = self._rx_thread, None
        if th is not None:
            self._rx_stop.set()
            th.join(1.0)

    def drain(self, now: float, limit: int = MAX_DRAIN_FRAMES) -> None:
        """Read up to ``limit`` frames waiting (a full socket buffer drops the newest: never fall behind)."""
        for _ in range(limit):
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self._receive_failed(exc, now)
                return
            if msg is None:
                return
            self.stats.frames += 1
            self.on_frame(msg, now)

    def _receive_failed(self, exc: Exception, now: float) -> None:
        """A receive error: BUS_ERROR, and reopen the interface (it may be gone)."""
        self.raise_fault(Fault.BUS_ERROR, now)
        log.warning("bus receive failed: %s", exc)
        self._reopen(now)

    def _reopen(self, now: float) -> None:
        if self.bus_factory is None:
            return
        try:
            self.bus.shutdown()
        except Exception:  # noqa: BLE001 - the old bus is dead anyway
            pass
        try:
            self.bus = self.bus_factory()
            self.tx.bus = self.bus
            log.warning("bus reopened")
        except Exception as exc:  # noqa: BLE001
            log.error("bus reopen failed: %s", exc)

    def on_frame(self, msg: can.Message, now: float) -> None:
        if msg.is_error_frame:
            self.stats.rejected["error_frame"] += 1
            self.raise_fault(Fault.BUS_ERROR, now)
            return
        if msg.arbitration_id not in self.codec.by_id or msg.is_extended_id:   # cheap: floods are foreign
            self.stats.rejected["unknown_id"] += 1
            return
        if self.tx.is_echo(msg):
            return                                         # our own frame echoed by the transport
        if self.tx.is_own(msg):
            self.stats.rejected["tx_conflict"] += 1
            self.raise_fault(Fault.TX_CONFLICT, now)
            return
        try:
            d = self.codec.decode(msg, now)
        except DecodeError as exc:
            self.stats.rejected[exc.kind.value] += 1
            fault = CHECK_FAULTS.get(exc.kind)
            if fault is not None:
                self.raise_fault(fault, now)
            log.debug("rejected frame: %s", exc)
            return
        if d.name == SYNC_MESSAGE:                        # taken by the codec's SecOC
            return
        st = self.rx.get(d.name)
        if st is None:                                    # a valid message that is not an input of ours
            self.stats.rejected["not_an_input"] += 1
            return
        if not st.check_counter(d.counter):
            self.stats.rejected["counter"] += 1
            self.raise_fault(Fault.E2E_ERROR, now)
            return
        if "TimestampMs" in d.signals and not self._fresh(st, d, now):
            return
        if d.name == "EgoState":
            if self.ego is not None and not _advances(self.ego.signals["TimestampMs"], d.signals["TimestampMs"]):
                self.stats.rejected["timestamp"] += 1
                return
            if self._implausible(d, now):
                return
            self.ego = d
            st.last = d
        elif d.name == "ObjectListHeader":
            self.objects_asm.on_header(d)
            st.last = d
            done = self.objects_asm.empty_list()
            if done is not None:
                self.objects = done
                self.scheduler.object_list_complete(now)
        elif d.name == "ObjectData":
            done = self.objects_asm.on_item(d)
            st.last = d
            if done is not None:
                self.objects = done
                self.scheduler.object_list_complete(now)
        elif d.name == "IntendedTrajHeader":
            self.traj_asm.on_header(d)
            st.last = d
        elif d.name == "IntendedTrajPoint":
            done = self.traj_asm.on_item(d)
            st.last = d
            if done is not None:
                self.intended = done

    # ------------------------------------------------------------------ snapshot
    def snapshot(self, now: float, faults: Fault | None = None) -> Scene | str:
        """A verifier Scene at ``now`` from the latest valid inputs, or the reason why there is none
        (``faults``: this cycle's, if the caller has them already)."""
        f = self.faults(now) if faults is None else faults
        if f & Fault.EGO_STALE:
            return "ego state stale or invalid"
        if f & Fault.OBJECTS_STALE:
            return "object list stale or invalid"
        if f & Fault.TRAJ_STALE:
            return "intended trajectory stale or invalid"
        e = self.ego.signals
        dt = max(0.0, now - self.ego.arrival)
        v = max(e["Speed"] + e["LonAccel"] * dt, 0.0) if e["Speed"] >= 0 else e["Speed"]
        dist = 0.5 * (e["Speed"] + v) * dt
        yaw = e["Yaw"] + e["YawRate"] * dt
        ym = e["Yaw"] + 0.5 * e["YawRate"] * dt
        ego = EgoState(now, e["PosX"] + dist * math.cos(ym), e["PosY"] + dist * math.sin(ym), yaw, v,
                       e["LonAccel"], e["Curvature"])
        t_obs = self.objects.header.arrival - self.cfg.sensor_latency_s
        obstacles = []
        for it in self.objects.items:
            s = it.signals
            cls = int(s["ObjClass"])
            obstacles.append(Obstacle(int(s["ObjId"]), ObjClass(cls) if 0 <= cls <= 6 else ObjClass.UNKNOWN, t_obs,
                                      s["PosX"], s["PosY"], s["Yaw"], s["Speed"], s["Length"], s["Width"],
                                      s["LonAccel"]))
        intended = _from_time(self._intended_trajectory(), now, self.cfg.params.failsafe.dt)
        if intended is None:
            return "intended trajectory ends before now"
        return Scene(ego, tuple(obstacles), intended, sensor_range=self._sensor_range(now, t_obs, v))

    def _sensor_range(self, now: float, t_obs: float, v: float) -> float:
        """The list's SensorRange around the ego's position now: shrunk by how far the ego can have driven
        since the list was taken (the circle around it then holds the one around it now)."""
        age = max(now - t_obs, 0.0)
        travel = (abs(v) + 0.5 * abs(self.cfg.params.vehicle.a_lon_min) * age) * age
        return max(float(self.objects.header.signals["SensorRange"]) - travel, 1e-3)

    def _intended_trajectory(self) -> Trajectory:
        """The latest intended trajectory as arrays, built once per received trajectory (10 Hz, not 20 Hz)."""
        if self._traj_cache is None or self._traj_cache[0] is not self.intended:
            h = self.intended.header.signals
            pts = self.intended.items
            arr = {k: np.array([p.signals[k] for p in pts]) for k in ("PosX", "PosY", "Yaw", "Speed", "LonAccel",
                                                                     "Curvature")}
            traj = Trajectory(self.intended.header.arrival, h["DtMs"] / 1e3, arr["PosX"], arr["PosY"], arr["Yaw"],
                              arr["Speed"], arr["LonAccel"], arr["Curvature"])
            self._traj_cache = (self.intended, traj)
        return self._traj_cache[1]

    # ------------------------------------------------------------------ the cycle
    def step(self, now: float | None = None) -> Command:
        """One cycle at ``now`` (gateway clock). Sends GatewayCommand before returning."""
        with self.lock:
            return self._step(now)

    def _step(self, now: float | None) -> Command:
        t_start = time.perf_counter()
        now = self.clock() if now is None else now
        self.stats.cycles += 1
        if self._rx_thread is None:
            self.drain(now, PRE_COMMAND_FRAMES)
        self.objects_asm.expire(now, self.cfg.period_s)
        self.traj_asm.expire(now, self.cfg.period_s)
        verdict: Verdict | None = None
        reason = ""
        adopted = False
        stages: dict = {}
        # 1. the command first, from the trajectory in execution (verified in an earlier cycle) with the
        #    fresh ego state for feedback: its latency after the inputs is the drain and a sample, not the
        #    verification; a trajectory verified in this cycle is executed from the next one on
        ego_now = None
        if self.ego is not None and not self.rx["EgoState"].stale(now):
            e = self.ego.signals
            ego_now = (e["PosX"], e["PosY"], e["Yaw"], e["Speed"])
        cmd = sample_command(self.active, now, ego_now, self.law)
        if cmd.mode == Mode.FAILSAFE and self.last_mode == Mode.NOMINAL:
            self.stats.interventions += 1
        self.last_mode = cmd.mode
        f = self.faults(now)
        stamp = int(now * 1000) & 0xFFFFFFFF
        if not f & Fault.TX_CONFLICT:
            self.tx.sync_freshness(now)
            if not self.tx.send("GatewayCommand", {"TimestampMs": stamp, "Mode": int(cmd.mode),
                                                   "TrajId": cmd.traj_id, "AccelRequest": cmd.accel,
                                                   "CurvatureRequest": cmd.curvature}):
                self.raise_fault(Fault.BUS_ERROR, now)
        command_ms = (time.perf_counter() - t_start) * 1e3
        if self._rx_thread is None:
            self.drain(now, MAX_DRAIN_FRAMES - PRE_COMMAND_FRAMES)
        # 2. verification within the budget, for the cycles to come
        if self.pending is not None and not self.pending.done():
            reason = "previous verification still running (late result will be discarded)"
        else:
            if self.pending is not None:                     # a late result: discarded, but say where
                late, self.pending = self.pending, None      # its time went
                try:
                    v, cpu_s, wall_s = late.result(timeout=0)
                    stages = {k: round(x, 1) for k, x in v.timings_ms.items()}
                    self.late.append(LateVerification(self._pending_cycle, wall_s * 1e3, cpu_s * 1e3, stages))
                    log.warning("late verification discarded: %s; stages %s; its thread got %.1f ms of CPU "
                                "in %.1f ms", v.reason, stages, cpu_s * 1e3, wall_s * 1e3)
                except Exception as exc:  # noqa: BLE001 - the verifier never raises; be safe anyway
                    log.warning("late verification failed: %r", exc)
            scene = self.snapshot(now, f)
            intended_id = int(self.intended.header.signals["TrajId"]) if self.intended else -1
            if isinstance(scene, str):
                reason = scene
            else:
                self.stats.verifications += 1
                verdict, reason = self._verify_within_budget(scene, t_start, now)
                if verdict is not None:
                    stages = dict(verdict.timings_ms)
                    self.stats.budget_exhausted += verdict.budget_exhausted
                    refused = self._refused(scene, verdict, now, stages) if verdict.verified else None
                    if refused is not None:
                        reason = refused
                    elif verdict.verified:
                        self.stats.verified += 1
                        self.active = ActiveTrajectory(verdict.trajectory, verdict.failsafe_start_index,
                                                       intended_id, now)
                        adopted = True
                    elif verdict.failure in (Failure.SOLVER, Failure.INTERNAL):
                        self.raise_fault(Fault.SOLVER_FAILURE, now)
        f = self.faults(now)
        if adopted and not f & Fault.TX_CONFLICT:
            self._send_verified(verdict, stamp)
        cycle_ms = (time.perf_counter() - t_start) * 1e3
        if now - self._last_status >= self.cfg.status_period_s - 1e-9:
            self._last_status = now
            state = State.STARTING if self.active is None else (State.RUNNING if not f else State.DEGRADED)
            if f & (Fault.TX_CONFLICT | Fault.BUS_ERROR):
                state = State.FAULT
            self.tx.send("GatewayStatus", {"State": int(state), "FaultFlags": int(f),
                                           "CycleTimeUs": min(int(cycle_ms * 1e3), 2 ** 32 - 1),
                                           "DeadlineMisses": self.stats.deadline_misses % 2 ** 32,
                                           "Interventions": self.stats.interventions % 2 ** 32})
        rec = CycleRecord(self.stats.cycles, now, cmd.mode.name,
                          "VERIFIED" if adopted else "NOT_VERIFIED", reason,
                          verdict.time_to_react if verdict is not None and verdict.verified else float("nan"),
                          cmd.traj_id, [x.name for x in Fault if x in f], stages, cycle_ms,
                          {k: (s.age(now) * 1e3 if math.isfinite(s.age(now)) else None) for k, s in self.rx.items()},
                          adopted,
                          {"x": ego_now[0], "y": ego_now[1], "yaw": ego_now[2], "v": ego_now[3]} if ego_now else None,
                          self.cfg.budget_s * 1e3, command_ms)
        self.last_record = rec
        if self.diag is not None:
            self.diag("cycle", rec)
            if adopted:
                self.diag("trajectory", verdict)
            if now - self._last_diag_status >= 1.0:
                self._last_diag_status = now
                self.diag("status", self.status_record(now, f))
        if self.watchdog is not None:
            self.watchdog()
        self.collect_garbage()
        return cmd

    def _refused(self, scene: Scene, verdict: Verdict, now: float, stages: dict) -> str | None:
        """The independent check of a verified trajectory before adoption (gateway/independent.py): None
        if it holds, else why it is not adopted (VERIFIER_INCONSISTENT, an error in the log, the scene
        written for ``fsgw replay-scene``)."""
        if self.independent is None:
            return None
        t, c = time.perf_counter(), time.thread_time()
        occ, route = self.verifier.full_occupancy(), self.verifier.last_route
        try:
            found = (self.independent.check(verdict.trajectory, occ, route.frame, scene)
                     if occ is not None and route is not None else "the verifier left no occupancy to check against")
        except Exception as exc:  # noqa: BLE001 - a check that cannot run refuses
            found = f"the independent check failed: {exc!r}"
        stages["independent_check"] = (time.perf_counter() - t) * 1e3
        stages["independent_check_cpu"] = (time.thread_time() - c) * 1e3
        if found is None:
            return None
        why = found if isinstance(found, str) else found.describe()
        self.stats.inconsistent += 1
        self.raise_fault(Fault.VERIFIER_INCONSISTENT, now)
        path = self._store_scene(scene, verdict, why)
        log.error("verified trajectory not adopted: %s (scene: %s)", why, path or "not written")
        return f"not adopted: independent check: {why}"

    def _store_scene(self, scene: Scene, verdict: Verdict, why: str) -> str | None:
        try:
            record = scenes.scene_record(scene, self.verifier.road, self.cfg.params, verdict.trajectory, why)
            path = scenes.write_scene(self.cfg.adoption.scene_dir, record, self.cfg.adoption.max_scene_files)
        except (OSError, ValueError, TypeError) as exc:
            log.error("cannot write the refused scene to %s: %s", self.cfg.adoption.scene_dir, exc)
            return None
        return None if path is None else str(path)

    def _verify_within_budget(self, scene: Scene, t_start: float, now: float) -> tuple[Verdict | None, str]:
        """The verdict on ``scene`` within the cycle's budget, or None and why not. A modelled budget
        (lock-step) is charged by the verifier's work model and waited for; a wall-clock one runs the
        verifier on its worker thread until the deadline (a late result is discarded next cycle)."""
        try:
            if self.cfg.budget_mode == BudgetMode.MODELLED:
                verdict = self.verifier.verify(scene, budget=ModelledBudget(self.cfg.budget_s - VERIFY_RESERVE_S))
                return verdict, verdict.reason
            budget = DeadlineBudget(t_start + self.cfg.budget_s - VERIFY_RESERVE_S)
            fut = self.pool.submit(self._verify_timed, scene, budget)
            remaining = self.cfg.budget_s - (time.perf_counter() - t_start)
            self.lock.release()                  # the receiver goes on while the verifier runs
            try:
                verdict, _, _ = fut.result(timeout=max(remaining, 0.0))
            finally:
                self.lock.acquire()
        except cf.TimeoutError:
            self.pending = fut
            self._pending_cycle = self.stats.cycles
            self.stats.deadline_misses += 1
            self.raise_fault(Fault.DEADLINE_MISS, now)
            return None, "verification missed the compute budget"
        except Exception as exc:  # noqa: BLE001 - the verifier never raises; be safe anyway
            self.raise_fault(Fault.SOLVER_FAILURE, now)
            return None, f"verifier crashed: {exc!r}"
        return verdict, verdict.reason

    def _verify_timed(self, scene, budget) -> tuple[Verdict, float, float]:
        """The verifier on the worker thread, with the CPU time that thread got and the wall time [s]."""
        c0, w0 = time.thread_time(), time.perf_counter()
        verdict = self.verifier.verify(scene, budget=budget)
        return verdict, time.thread_time() - c0, time.perf_counter() - w0

    def collect_garbage(self) -> None:
        """With the automatic collector off (realtime_tuning), collect after the cycle's work: the young
        generation every cycle, the middle one every 10th, everything every GC_FULL_EVERY-th cycle."""
        if gc.isenabled():
            return
        n = self.stats.cycles
        gc.collect(2 if n % GC_FULL_EVERY == 0 else 1 if n % 10 == 0 else 0)

    def status_record(self, now: float, f: Fault | None = None) -> dict:
        """Counters, faults and uptime (the 1 Hz diagnostics status)."""
        f = self.faults(now) if f is None else f
        st = self.stats
        return {"t": now, "uptime_s": now - self.started, "cycles": st.cycles, "verifications": st.verifications,
                "verified": st.verified, "deadline_misses": st.deadline_misses,
                "budget_exhausted": st.budget_exhausted, "interventions": st.interventions,
                "inconsistent": st.inconsistent,
                "frames": st.frames, "rejected": dict(st.rejected), "faults": [x.name for x in Fault if x in f],
                "tx": dict(self.tx.sent), "tx_errors": dict(self.tx.errors),
                "counter_errors": {k: dict(v.errors) for k, v in self.rx.items() if v.errors},
                "assembly_errors": {"objects": dict(self.objects_asm.errors), "trajectory": dict(self.traj_asm.errors)}}

    def _send_verified(self, verdict: Verdict, stamp: int) -> None:
        tr = verdict.trajectory
        n = min(len(tr), 255)
        tid = self.active.traj_id if self.active else 0
        self.tx.send("VerifiedTrajHeader", {"TimestampMs": stamp, "TrajId": tid, "NumPoints": n,
                                            "DtMs": int(round(tr.dt * 1000)),
                                            "FailSafeStartIndex": min(verdict.failsafe_start_index, 254),
                                            "Verdict": 0})
        for i in range(n):
            self.tx.send("VerifiedTrajPoint", {"TrajId": tid, "PointIndex": i, "PosX": float(tr.x[i]),
                                               "PosY": float(tr.y[i]),
                                               "Yaw": float(math.remainder(tr.yaw[i], 2 * math.pi)),
                                               "Speed": float(np.clip(tr.v[i], -100, 100)),
                                               "LonAccel": float(np.clip(tr.a[i], -20, 20)),
                                               "Curvature": float(np.clip(tr.kappa[i], -0.3, 0.3))})

    def run(self, stop: threading.Event, max_cycles: int | None = None, keep_going: bool = False,
            after_cycle: Callable[[float], None] | None = None) -> None:
        """The fixed-period loop on the gateway's clock until ``stop`` is set (with the receiver thread;
        the phase follows the object lists, gateway/schedule.py). ``keep_going``: a cycle that raises is
        logged and counted (``stats.cycle_errors``) and the loop goes on, as the service runs (that cycle
        sends nothing: the vehicle side's own timeout then applies); otherwise the exception ends the
        loop. ``after_cycle(t)`` after every cycle, t its start."""
        self.start_receiver()
        self.scheduler.next_t = self.clock()
        n = 0
        while not stop.is_set():
            now = self.clock()
            try:
                self.step(now)
            except Exception:  # noqa: BLE001 - the service logs and goes on
                if not keep_going:
                    raise
                log.exception("cycle failed")
                self.stats.cycle_errors += 1
            if after_cycle is not None:
                after_cycle(now)
            n += 1
            if max_cycles is not None and n >= max_cycles:
                break
            with self.lock:
                next_t = self.scheduler.advance(self.clock())
            stop.wait(max(0.0, next_t - self.clock()))

    def close(self) -> None:
        self.stop_receiver()
        self.pool.shutdown(wait=False, cancel_futures=True)


def _advances(prev: float, new: float) -> bool:
    diff = (int(new) - int(prev)) % 2 ** 32
    return 0 < diff < 2 ** 31


def _from_time(traj: Trajectory, now: float, dt: float) -> Trajectory | None:
    """The part of ``traj`` from ``now`` on, resampled every dt (None if it ends before now + dt)."""
    end = traj.t0 + traj.duration
    if end < now + dt:
        return None
    n = int(math.floor((end - now) / dt + 1e-9)) + 1
    ts = now + dt * np.arange(n)
    src = traj.times
    yaw = np.unwrap(traj.yaw)
    t_clip = np.clip(ts, src[0], src[-1])
    return Trajectory(now, dt, np.interp(t_clip, src, traj.x), np.interp(t_clip, src, traj.y),
                      np.interp(t_clip, src, yaw), np.interp(t_clip, src, traj.v), np.interp(t_clip, src, traj.a),
                      np.interp(t_clip, src, traj.kappa))
