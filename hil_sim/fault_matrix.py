"""The fault-injection matrix: each fault closed-loop against the real gateway, with its safe reaction
measured from the gateway's own cycle records and the simulator's independent collision judge.

A case runs the ``cruise`` scenario (steady NOMINAL), injects one fault in the window [T_ON, T_OFF) and
measures: the first cycle at which the expected fault flag is raised and nothing new is adopted (the time
to the safe reaction), that no trajectory is adopted while a stale flag is raised, that the command keeps
following the last verified trajectory, whether the gateway recovers (adopts and is NOMINAL again) after
the fault clears, and collisions. ``hil-sim faults`` runs the whole matrix and writes the table.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Callable

from gateway.app import Gateway
from gateway.config import BudgetMode, Config
from gateway.resources import road_map
from verifier import SolverError, Verifier
from verifier.qp import CheckedQP

from .faults import INPUTS, Fault, FaultyBus
from .priority import service_priority

T_ON, T_OFF = 4.0, 7.0          # fault window (simulated s after the start)
T_BASE = 100.0                  # the gateway clock at the scenario start (run_scenario's default)
RECOVER_WITHIN = 2.0            # s after T_OFF to be NOMINAL with a new verified trajectory
EGO = ("EgoState",)
OBJECTS = ("ObjectListHeader", "ObjectData")
PLANNER = ("IntendedTrajHeader", "IntendedTrajPoint")
STREAMS = {"ego state": EGO, "object list": OBJECTS, "intended trajectory": PLANNER}
STALE_FLAG = {EGO: "EGO_STALE", OBJECTS: "OBJECTS_STALE", PLANNER: "TRAJ_STALE"}


@dataclass
class Case:
    """One row of the matrix. ``flag``: the fault flag that must be raised (None: the fault is tolerated);
    ``detect_within``: the bound on the time to the safe reaction [s]."""

    name: str
    faults: list[Fault] = field(default_factory=list)
    flag: str | None = None
    detect_within: float = 0.1
    reaction: str = ""
    ci: bool = True                                  # part of the CI subset
    beside: Callable[[Gateway, Callable[[], float]], contextlib.AbstractContextManager] | None = None   # e.g. a peer
    verifier: Callable[[Config, Callable[[], float]], Verifier] | None = None      # the gateway's, through its seam
    scenario: str = "cruise"
    config: object = None                            # a gateway Config (default: run_scenario's)
    early: tuple[str, ...] = ()                      # flags that may mark the safe reaction before ``flag``
    invalidates: bool = True                         # False: the fault is flagged but tolerated (inputs stay valid)
    budget_mode: BudgetMode | None = None            # None: run_scenario's (modelled in lock-step)


@dataclass
class Row:
    name: str
    reaction: str
    flag: str | None
    flag_raised: bool
    time_to_safe_ms: float | None
    adopted_while_stale: int
    adopted_during: int
    cycles_during: int
    continued_last_verified: bool
    recovered: bool
    recover_ms: float | None
    collision: bool
    injected: int
    deadline_misses: int
    flags_seen: list = field(default_factory=list)
    cycle_ms_p99: float | None = None                # during the fault window
    ok: bool = False
    problems: list = field(default_factory=list)

    def md(self) -> str:
        t = "-" if self.time_to_safe_ms is None else f"{self.time_to_safe_ms:.0f} ms"
        rec = ("yes, " + (f"{self.recover_ms:.0f} ms" if self.recover_ms is not None else "")) if self.recovered \
            else "NO"
        flag = f"{self.flag} {'raised' if self.flag_raised else 'NOT raised'}" if self.flag else \
            ("seen: " + ", ".join(self.flags_seen) if self.flags_seen else "none")
        return (f"| {self.name} | {self.reaction} | {flag} | {t} | {self.adopted_during}/{self.cycles_during} | "
                f"{'yes' if self.continued_last_verified else 'NO'} | {rec} | {'YES' if self.collision else 'no'} | "
                f"{'pass' if self.ok else 'FAIL: ' + '; '.join(self.problems)} |")


MD_HEADER = ("| fault | expected reaction | flag | time to safe reaction | adopted during fault | "
             "command continued last verified | recovered to NOMINAL (after clear) | collision | result |\n"
             "|---|---|---|---|---|---|---|---|---|")


def _in_window(clock: Callable[[], float]) -> bool:
    return T_ON <= clock() - T_BASE < T_OFF


def _raising_verifier(cfg: Config, clock: Callable[[], float]) -> Verifier:
    """A verifier whose verify() raises (a bug in it) while the fault is on."""

    class Raising(Verifier):
        def verify(self, *a, **k):
            if _in_window(clock):
                raise RuntimeError("injected verifier exception")
            return super().verify(*a, **k)

    return Raising(road_map(cfg), cfg.params)


def _faulty_qp_verifier(mode: str) -> Callable[[Config, Callable[[], float]], Verifier]:
    """A verifier whose QPs fail ("fail") or take 40 ms longer each ("slow", a hung solver) while the fault
    is on: the QP class is the verifier's seam."""

    def make(cfg: Config, clock: Callable[[], float]) -> Verifier:
        class FaultyQP(CheckedQP):
            def solve(self):
                if _in_window(clock):
                    if mode == "fail":
                        raise SolverError(f"{self.name}: injected OSQP failure")
                    time.sleep(0.04)                  # past the budget
                return super().solve()

        return Verifier(road_map(cfg), cfg.params, qp_class=FaultyQP)

    return make


@contextlib.contextmanager
def _zenoh_peer(gw: Gateway, clock, endpoint: str, behaviour: str):
    """A diagnostics subscriber on ``endpoint``: absent, slow (each sample takes 100 ms), or going away at
    T_ON (its session closes mid-run)."""
    import threading

    import zenoh

    from gateway.dash.source import viewer_config

    if behaviour == "absent":
        yield
        return
    sess = zenoh.open(viewer_config([endpoint]))

    def slow(_sample) -> None:
        time.sleep(0.1)

    sub = sess.declare_subscriber("fsgw/**", slow if behaviour == "slow" else (lambda _s: None))
    stop = threading.Event()

    def leave() -> None:
        while not stop.is_set() and clock() - T_BASE < T_ON:
            time.sleep(0.01)
        if not stop.is_set():
            sess.close()

    th = threading.Thread(target=leave, daemon=True)
    if behaviour == "going away":
        th.start()
    try:
        yield
    finally:
        stop.set()
        with contextlib.suppress(Exception):
            sub.undeclare()
            sess.close()


def _zenoh_case(behaviour: str) -> Case:
    import socket

    from .runner import diagnostics_config

    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    return Case(f"Zenoh peer {behaviour}", [], None, 0.1,
                "diagnostics dropped (bounded queue); cycle, verdicts and commands unaffected",
                ci=behaviour == "going away",
                beside=lambda gw, clk: _zenoh_peer(gw, clk, ep, behaviour), config=diagnostics_config([ep], "faults"))


def cases() -> list[Case]:
    out: list[Case] = []
    for sname, ids in STREAMS.items():
        for p in (0.01, 0.10, 0.30):
            tolerated = p <= 0.01
            out.append(Case(f"frame loss {p:.0%} on {sname}", [Fault("loss", ids, T_ON, T_OFF, p=p, seed=7)],
                            None if tolerated else None, reaction="single losses tolerated (counted); lists "
                            "or trajectories with a lost frame rejected; stale input -> continue last verified",
                            ci=(p == 0.30 and ids != PLANNER)))
        out.append(Case(f"{sname} stops", [Fault("silence", ids, T_ON, T_OFF)], STALE_FLAG[ids],
                        {EGO: 0.06, OBJECTS: 0.15, PLANNER: 0.3}[ids] + 0.1,
                        "timeout -> stale -> not verified, continue last verified"))
    out += [
        Case("delayed ego state (300 ms)", [Fault("delay", EGO, T_ON, T_OFF, delay_s=0.3)], "E2E_ERROR", 0.1,
             "nothing arrives in time -> EGO_STALE; late frames rejected by sender timestamp (E2E_ERROR)",
             early=("EGO_STALE",)),
        Case("delayed object list (250 ms)", [Fault("delay", OBJECTS, T_ON, T_OFF, delay_s=0.25)], "E2E_ERROR",
             0.25, "OBJECTS_STALE, then late lists rejected by sender timestamp", ci=False, early=("OBJECTS_STALE",)),
        Case("duplicated frames (all inputs)", [Fault("duplicate", INPUTS, T_ON, T_OFF, p=1.0)], "AUTH_ERROR", 0.1,
             "duplicates rejected by their freshness value (SecOC, flagged); originals used, verification goes on",
             invalidates=False),
        Case("reordered frames (ego state)", [Fault("reorder", EGO, T_ON, T_OFF, p=0.5, seed=3)], "AUTH_ERROR",
             0.1, "out-of-order frames rejected (SecOC freshness value); the rest used", ci=False, invalidates=False),
        Case("corrupted CRC (ego state)", [Fault("crc", EGO, T_ON, T_OFF)], "E2E_ERROR", 0.1,
             "every frame rejected (CRC) -> EGO_STALE, continue last verified"),
        Case("corrupted CRC (intended trajectory, 30 %)", [Fault("crc", PLANNER, T_ON, T_OFF, p=0.3, seed=5)],
             "E2E_ERROR", 0.35, "trajectories with a bad frame rejected; the last valid one is used until its "
             "timeout (300 ms), then TRAJ_STALE", ci=False, early=("TRAJ_STALE",)),
        Case("counter jumps (ego state)", [Fault("counter_jump", EGO, T_ON, T_OFF, p=0.5, seed=11)], "E2E_ERROR",
             0.1, "jumps rejected, saturating score invalidates the stream", ci=False),
        Case("replayed old frames (ego state)", [Fault("replay", EGO, T_ON, T_OFF, p=0.5, seed=13)], "AUTH_ERROR",
             0.2, "replays rejected (SecOC freshness value); the authentic frames used", invalidates=False,
             early=("EGO_STALE",)),
        Case("out-of-range value (ego speed 300 m/s)", [Fault("out_of_range", EGO, T_ON, T_OFF, signal="Speed",
                                                               raw=30000)],
             "RANGE_ERROR", 0.1, "range check rejects (valid CRC, counter and MAC) -> EGO_STALE"),
        Case("out-of-range value (object position)", [Fault("out_of_range", ("ObjectData",), T_ON, T_OFF,
                                                             signal="PosX", raw=2_100_000_000)],
             "RANGE_ERROR", 0.2, "range check rejects -> list incomplete; the last valid list is used until its "
             "timeout (150 ms), then OBJECTS_STALE", ci=False, early=("OBJECTS_STALE",)),
        Case("error frames (bus-off storm)", [Fault("error_frames", INPUTS, T_ON, T_OFF)], "BUS_ERROR", 0.1,
             "BUS_ERROR raised; inputs still valid are used", invalidates=False),
        Case("CAN interface gone", [Fault("interface_gone", INPUTS, T_ON, T_OFF)], "BUS_ERROR", 0.1,
             "BUS_ERROR, reopen attempted each cycle, inputs stale -> continue last verified"),
        Case("verifier exception", [], "SOLVER_FAILURE", 0.1, "exception caught -> not verified, continue last",
             verifier=_raising_verifier),
        Case("QP failure (every OSQP solve)", [], None, 0.1,
             "closed-form fallback profiles or not verified; never an unchecked QP result",
             verifier=_faulty_qp_verifier("fail")),
        Case("QP timeout (every solve +40 ms)", [], "DEADLINE_MISS", 0.1,
             "late result discarded, command on time from the last verified trajectory",
             verifier=_faulty_qp_verifier("slow"), budget_mode=BudgetMode.WALL_CLOCK),
    ]
    out += [_zenoh_case(b) for b in ("absent", "slow", "going away")]
    return out


def run_case(case: Case) -> Row:
    from .runner import run_scenario
    from .scenario import load_scenario

    sc = load_scenario(case.scenario)
    recs: list[tuple] = []
    bus_box: list[FaultyBus] = []
    ctx: list = []

    def wrap(bus, clock):
        fb = FaultyBus(bus, lambda: clock() - T_BASE, case.faults)
        bus_box.append(fb)
        return fb

    def on_gateway(gw: Gateway) -> None:
        if case.beside is not None:
            cm = case.beside(gw, gw.clock)
            cm.__enter__()
            ctx.append(cm)

    def on_cycle(gw: Gateway, now: float, cmd) -> None:
        r = gw.last_record
        recs.append((now - T_BASE, r.mode, r.adopted, set(r.faults), id(gw.active) if gw.active else None,
                     r.cycle_ms))

    realtime = case.budget_mode == BudgetMode.WALL_CLOCK
    try:
        with service_priority() if realtime else contextlib.nullcontext():    # a wall-clock budget, as deployed
            res = run_scenario(sc, wrap_gateway_bus=wrap, on_gateway=on_gateway, on_cycle=on_cycle,
                               config=case.config, verifier=case.verifier, budget_mode=case.budget_mode)
    finally:
        for cm in ctx:
            cm.__exit__(None, None, None)
    return evaluate(case, recs, res.collision, sum(f.injected for f in case.faults), res.deadline_misses)


def evaluate(case: Case, recs: list[tuple], collision: bool, injected: int, misses: int) -> Row:
    during = [r for r in recs if T_ON <= r[0] < T_OFF]
    stale_flags = {"EGO_STALE", "OBJECTS_STALE", "TRAJ_STALE"}
    adopted_while_stale = sum(1 for r in recs if r[2] and r[3] & stale_flags)
    t_detect = None
    if case.flag:
        flag_seen = any(case.flag in r[3] for r in during)
        for r in during:
            if ({case.flag, *case.early} & r[3]) and (not r[2] or not case.invalidates):
                t_detect = r[0]
                break
        if not flag_seen:
            t_detect = None
    # from the safe reaction on, while inputs are invalid, the command follows the trajectory that was
    # verified last (the same ActiveTrajectory object) or a newly verified one - never anything else
    continued = True
    start = t_detect if t_detect is not None else T_ON
    active = None
    for r in recs:
        if start <= r[0] < T_OFF:
            if active is None:
                active = r[4]
            elif r[4] != active and not r[2]:
                continued = False
            if r[2]:
                active = r[4]
    t_rec = None
    for r in recs:
        if r[0] >= T_OFF and r[2] and r[1] == "NOMINAL":
            t_rec = r[0]
            break
    row = Row(case.name, case.reaction, case.flag, t_detect is not None,
              None if t_detect is None else (t_detect - T_ON) * 1e3, adopted_while_stale,
              sum(1 for r in during if r[2]), len(during), continued,
              t_rec is not None and t_rec - T_OFF <= RECOVER_WITHIN, None if t_rec is None else (t_rec - T_OFF) * 1e3,
              collision, injected, misses, sorted(set().union(*[r[3] for r in during])) if during else [],
              _p99([r[5] for r in during]))
    if case.flag and not row.flag_raised:
        row.problems.append(f"{case.flag} not raised")
    if row.time_to_safe_ms is not None and row.time_to_safe_ms > case.detect_within * 1e3 + 1e-6:
        row.problems.append(f"safe reaction after {row.time_to_safe_ms:.0f} ms > {case.detect_within * 1e3:.0f} ms")
    if adopted_while_stale:
        row.problems.append(f"{adopted_while_stale} adoption(s) on stale input")
    if not continued:
        row.problems.append("command left the last verified trajectory")
    if not row.recovered:
        row.problems.append("did not recover")
    if collision:
        row.problems.append("collision")
    if case.faults and injected == 0:
        row.problems.append("nothing injected")
    row.ok = not row.problems
    return row


def _p99(xs: list[float]) -> float | None:
    import numpy as np

    return float(np.percentile(xs, 99)) if xs else None


def markdown(rows: list[Row]) -> str:
    return MD_HEADER + "\n" + "\n".join(r.md() for r in rows) + "\n"
