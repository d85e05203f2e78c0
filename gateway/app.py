"""The gateway on a given python-can Bus: the fixed-period cycle with a compute budget.

    from gateway.app import Gateway
    gw = Gateway(bus, config)          # any python-can BusABC (virtual, socketcan, udp_multicast)
    gw.run(stop_event)                 # or gw.step(now) per cycle, for lock-step simulation

One cycle: read the bus -> GatewayCommand sampled from the trajectory in execution -> the latest valid
inputs as a Scene, verified within the budget -> adopt it (after the independent check) -> the adopted
trajectory, GatewayStatus and the diagnostics record out. The parts: ``inputs`` (receive checks and the
latest inputs), ``link`` (the bus, the receiver thread), ``snapshot`` (the Scene), ``worker`` (the
budgeted verification), ``adoption`` (the independent check), ``outputs`` (the frames sent), ``faults``,
``records``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import can

from verifier import Failure, Scene, Verdict, Verifier

from .adoption import AdoptionCheck
from .ahead import RoutesAhead, prepare
from .codec import Codec
from .command import ActiveTrajectory, Command, Mode, sample_command
from .config import Config
from .resources import road_map, secoc_of
from .faults import Fault, FaultBook, names
from .inputs import Inputs
from .link import BusLink
from .outputs import gateway_state, send_command, send_status, send_verified
from .records import CycleRecord, Stats
from .runtime import collect_after_cycle, short_switch_interval
from .schedule import CycleScheduler
from .snapshot import SceneBuilder
from .tx import Transmitter
from .worker import VerifyWorker

log = logging.getLogger("fsgw")

PRE_COMMAND_FRAMES = 256  # lock-step: frames read before the command (a cycle's own inputs are < 200); the
                          # rest after it, so that a flood delays the verification, never the command
MAX_DRAIN_FRAMES = 10000  # per cycle
OBJECTS_PERIOD_S = 0.1  # the scene's objects to the diagnostics at most this often (10 Hz)


@dataclass
class Outcome:
    """A cycle's verification: the verdict (None: none ran, or it missed the budget), why, whether its
    trajectory was adopted, and the stage times [ms]."""

    verdict: Verdict | None = None
    reason: str = ""
    adopted: bool = False
    stages: dict = field(default_factory=dict)
    scene: Scene | None = None          # the scene verified (for the diagnostics' objects)


class Gateway:
    """The gateway process logic on one bus (I/O and time live here, not in the verifier)."""

    def __init__(self, bus: can.BusABC, config: Config, codec: Codec | None = None,
                 verifier: Verifier | None = None, clock: Callable[[], float] = time.monotonic,
                 diagnostics: Callable[[str, dict], None] | None = None,
                 watchdog: Callable[[], None] | None = None,
                 bus_factory: Callable[[], can.BusABC] | None = None) -> None:
        self.cfg = config
        self.codec = codec or Codec(secoc=secoc_of(config.secoc))
        self.verifier = verifier or Verifier(road_map(config), config.params)
        prepare(self.verifier)                        # map tables and routes before the first cycle
        self.ahead = RoutesAhead(self.verifier, config.period_s)
        self.clock = clock
        self.diag = diagnostics
        self.watchdog = watchdog
        self.stats = Stats()
        self.fault_book = FaultBook()
        # the receive state is shared with the receiver thread, if one runs (start_receiver); a cycle holds
        # the lock except while it waits for the verifier
        self.lock = threading.RLock()
        self.tx = Transmitter(bus, self.codec)
        self.scheduler = CycleScheduler(config.period_s, clock(), config.align_offset_s,
                                        align=config.align_to_objects)
        self.inputs = Inputs(config, self.codec, self.tx, self.fault_book, self.stats.rejected,
                             self.scheduler.object_list_complete)
        self.link = BusLink(bus, self.tx, self.fault_book, self.stats, self.inputs.on_frame, clock, self.lock,
                            bus_factory)
        self.scenes = SceneBuilder(config)
        self.worker = VerifyWorker(self.verifier, config, self.fault_book, self.stats, self.lock)
        self.adoption = AdoptionCheck(self.verifier, config)
        self.law = config.command_law()
        self.active: ActiveTrajectory | None = None
        self.last_mode = Mode.STANDSTILL
        self.last_record: CycleRecord | None = None
        self.started = clock()
        self._last_status = -math.inf
        self._last_diag_status = -math.inf
        self._last_diag_objects = -math.inf
        short_switch_interval()
        # frames queued while starting up (the map and lane tables take a while) are of unknown age
        self.flushed = self.link.flush()
        if self.flushed:
            log.info("discarded %d frames queued during start-up", self.flushed)

    def raise_fault(self, f: Fault, now: float) -> None:
        self.fault_book.raise_fault(f, now)

    def faults(self, now: float) -> Fault:
        """The event faults still held and the inputs' staleness at ``now``."""
        return self.fault_book.held(now) | self.inputs.stale(now)

    def snapshot(self, now: float, faults: Fault | None = None) -> Scene | str:
        """A verifier Scene at ``now`` from the latest valid inputs, or the reason why there is none
        (``faults``: this cycle's, if the caller has them already)."""
        return self.scenes.scene(self.inputs, now, self.faults(now) if faults is None else faults)

    def start_receiver(self) -> None:
        """Check and assemble frames on a thread of their own as they arrive (real-time use): a cycle then
        only takes the snapshot, so its command follows the last input by the time to the cycle start, not
        by the decoding of a whole period's backlog. With the receiver running, a cycle does not read the bus."""
        self.link.start()

    def stop_receiver(self) -> None:
        self.link.stop()

    def drain(self, now: float, limit: int = MAX_DRAIN_FRAMES) -> None:
        self.link.drain(now, limit)

    # ------------------------------------------------------------------ the cycle
    def step(self, now: float | None = None) -> Command:
        """One cycle at ``now`` (gateway clock). Sends GatewayCommand before returning; then, in the idle
        part of the period, builds the routes near the ego that are not built yet (gateway/ahead.py)."""
        t_start = time.perf_counter()
        now = self.clock() if now is None else now
        with self.lock:
            cmd = self._step(now)
            ego = self.inputs.ego_now(now)
        if not self.worker.busy():                    # a late verification still uses the verifier
            self.ahead.after_cycle(t_start, ego)
        return cmd

    def _step(self, now: float) -> Command:
        t_start = time.perf_counter()
        self.stats.cycles += 1
        self._read(now, PRE_COMMAND_FRAMES)
        self.inputs.expire(now)
        ego_now = self.inputs.ego_now(now)
        cmd, f, stamp = self._command(now, ego_now)
        command_ms = (time.perf_counter() - t_start) * 1e3
        self._read(now, MAX_DRAIN_FRAMES - PRE_COMMAND_FRAMES)
        out = self._verification(now, f, t_start)
        f = self.faults(now)
        if out.adopted and not f & Fault.TX_CONFLICT:
            send_verified(self.tx, out.verdict, self.active.traj_id, stamp)
        cycle_ms = (time.perf_counter() - t_start) * 1e3
        if now - self._last_status >= self.cfg.status_period_s - 1e-9:
            self._last_status = now
            send_status(self.tx, gateway_state(self.active is not None, f), f, cycle_ms, self.stats)
        self.last_record = self._record(now, cmd, out, f, ego_now, cycle_ms, command_ms)
        self._publish(now, out, f)
        if self.watchdog is not None:
            self.watchdog()
        self.collect_garbage()
        return cmd

    def _read(self, now: float, limit: int) -> None:
        """The frames waiting, unless the receiver thread reads them."""
        if not self.link.receiving:
            self.link.drain(now, limit)

    def _command(self, now: float, ego_now: tuple | None) -> tuple[Command, Fault, int]:
        """The command first, from the trajectory in execution (verified in an earlier cycle) with the fresh
        ego state for feedback: its latency after the inputs is the drain and a sample, not the verification;
        a trajectory verified in this cycle is executed from the next one on. With the cycle's faults and
        its timestamp [ms]."""
        cmd = sample_command(self.active, now, ego_now, self.law)
        if cmd.mode == Mode.FAILSAFE and self.last_mode == Mode.NOMINAL:
            self.stats.interventions += 1
        self.last_mode = cmd.mode
        f = self.faults(now)
        stamp = int(now * 1000) & 0xFFFFFFFF
        if not f & Fault.TX_CONFLICT and not send_command(self.tx, cmd, stamp, now):
            self.raise_fault(Fault.BUS_ERROR, now)
        return cmd, f, stamp

    def _verification(self, now: float, f: Fault, t_start: float) -> Outcome:
        """The latest inputs verified within the budget, for the cycles to come."""
        if self.worker.busy():
            return Outcome(reason="previous verification still running (late result will be discarded)")
        stages = self.worker.collect_late()
        scene = self.snapshot(now, f)
        if isinstance(scene, str):
            return Outcome(reason=scene, stages=stages)
        intended_id = self.inputs.intended_id()          # before the lock is released for the verifier
        self.stats.verifications += 1
        verdict, reason = self.worker.verify(scene, t_start, now)
        if verdict is None:
            return Outcome(reason=reason, stages=stages, scene=scene)
        return replace(self._adopt(scene, verdict, intended_id, now), scene=scene)

    def _adopt(self, scene: Scene, verdict: Verdict, intended_id: int, now: float) -> Outcome:
        """A verified trajectory that passes the independent check becomes the one in execution."""
        stages = dict(verdict.timings_ms)
        self.stats.budget_exhausted += verdict.budget_exhausted
        if not verdict.verified:
            if verdict.failure in (Failure.SOLVER, Failure.INTERNAL):
                self.raise_fault(Fault.SOLVER_FAILURE, now)
            return Outcome(verdict=verdict, reason=verdict.reason, stages=stages)
        refused = self.adoption.refusal(scene, verdict, stages)
        if refused is not None:
            self.stats.inconsistent += 1
            self.raise_fault(Fault.VERIFIER_INCONSISTENT, now)
            return Outcome(verdict=verdict, reason=f"not adopted: independent check: {refused}", stages=stages)
        self.stats.verified += 1
        self.active = ActiveTrajectory(traj=verdict.trajectory, failsafe_start=verdict.failsafe_start_index,
                                       traj_id=intended_id, adopted_at=now)
        return Outcome(verdict=verdict, reason=verdict.reason, adopted=True, stages=stages)

    # ------------------------------------------------------------------ what a cycle reports
    def _record(self, now: float, cmd: Command, out: Outcome, f: Fault, ego_now: tuple | None,
                cycle_ms: float, command_ms: float) -> CycleRecord:
        v = out.verdict
        return CycleRecord(cycle=self.stats.cycles, t=now, mode=cmd.mode.name,
                           verdict="VERIFIED" if out.adopted else "NOT_VERIFIED", reason=out.reason,
                           time_to_react=v.time_to_react if v is not None and v.verified else float("nan"),
                           traj_id=cmd.traj_id, faults=names(f), stages_ms=out.stages, cycle_ms=cycle_ms,
                           input_age_ms=self.inputs.ages_ms(now), adopted=out.adopted,
                           ego=dict(zip(("x", "y", "yaw", "v"), ego_now)) if ego_now else None,
                           budget_ms=self.cfg.budget_s * 1e3, command_ms=command_ms)

    def _publish(self, now: float, out: Outcome, f: Fault) -> None:
        """The cycle record (and the adopted trajectory; the status at 1 Hz) to the diagnostics tap."""
        if self.diag is None:
            return
        self.diag("cycle", self.last_record)
        if out.adopted:
            self.diag("trajectory", out.verdict)
        if out.scene is not None and now - self._last_diag_objects >= OBJECTS_PERIOD_S - 1e-9:
            self._last_diag_objects = now
            self.diag("objects", out.scene)
        if now - self._last_diag_status >= 1.0:
            self._last_diag_status = now
            self.diag("status", self.status_record(now, f))

    def status_record(self, now: float, f: Fault | None = None) -> dict:
        """Counters, faults and uptime (the 1 Hz diagnostics status)."""
        f = self.faults(now) if f is None else f
        st = self.stats
        return {"t": now, "uptime_s": now - self.started, "cycles": st.cycles, "verifications": st.verifications,
                "verified": st.verified, "deadline_misses": st.deadline_misses,
                "budget_exhausted": st.budget_exhausted, "interventions": st.interventions,
                "inconsistent": st.inconsistent, "frames": st.frames, "rejected": dict(st.rejected),
                "faults": names(f), "tx": dict(self.tx.sent), "tx_errors": dict(self.tx.errors),
                **self.inputs.errors()}

    def collect_garbage(self) -> None:
        collect_after_cycle(self.stats.cycles)

    # ------------------------------------------------------------------ the loop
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
        self.worker.close()
