"""``fsgw replay``: a recorded CAN log through the current gateway in lock-step, on a virtual bus.

The log's inputs (the frames the gateway did not send) go to a fresh gateway; it is stepped at the times of
the recorded GatewayCommands (their ``TimestampMs``: the live gateway's clock), each step after the inputs
recorded up to that command, so a log of a lock-step run replays to the same verdicts. Where the log has no
commands (a vehicle bus recorded without the gateway), the gateway is stepped every period from the first
input's log time. Each step's command and verified-trajectory frames are compared with the recorded ones
(every signal but the E2E and SecOC fields), and the report counts interventions, verified cycles, time in
each mode and the faults raised. The budget is the work model (``modelled``): a replay's verdicts do not
depend on the machine.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import can

from .app import Gateway
from .codec import TRAILER_SIGNALS, Codec
from .config import BudgetMode, Config
from .secoc import SYNC_MESSAGE, Node

OUTPUTS = ("GatewayCommand", "GatewayStatus", "VerifiedTrajHeader", "VerifiedTrajPoint")
COMPARED = ("GatewayCommand", "VerifiedTrajHeader", "VerifiedTrajPoint")     # GatewayStatus has wall-clock times
NOT_COMPARED = ("CRC", "Counter", *TRAILER_SIGNALS)                          # the replay's own freshness values
_channels = itertools.count()


@dataclass(frozen=True)
class Intervention:
    """A change from NOMINAL to FAILSAFE: when, and why the cycle before was not verified."""

    t: float
    reason: str
    time_to_react: float          # of the trajectory in execution when it began [s]


@dataclass
class Series:
    """Per replayed cycle: its time [s], mode, cycle time and budget [ms], the live gateway's compute time
    from the log's GatewayStatus [ms] (NaN where the log has none), and the time-to-react of the trajectory
    it adopted [s] (NaN if it adopted none): the plots of ``fsgw replay --html``."""

    t: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    cycle_ms: list[float] = field(default_factory=list)
    budget_ms: list[float] = field(default_factory=list)
    live_cycle_ms: list[float] = field(default_factory=list)
    time_to_react: list[float] = field(default_factory=list)

    def add(self, rec, live_cycle_ms: float = math.nan) -> None:
        self.t.append(rec.t)
        self.mode.append(rec.mode)
        self.cycle_ms.append(rec.cycle_ms)
        self.budget_ms.append(rec.budget_ms)
        self.live_cycle_ms.append(live_cycle_ms)
        self.time_to_react.append(rec.time_to_react if rec.adopted else math.nan)


@dataclass(frozen=True)
class Step:
    """One replayed cycle: the log's frames before ``upto`` go first, then the gateway steps at ``t`` (its
    clock [s]); ``recorded``: the live gateway's compared outputs (None: the log has no commands);
    ``live_cycle_ms``: the live gateway's compute time from its GatewayStatus (NaN: none in this step)."""

    upto: int
    t: float
    recorded: list[tuple[str, dict]] | None = None
    live_cycle_ms: float = math.nan


@dataclass
class ReplayReport:
    """One log's replay (``fsgw replay --json``; ``series`` only in the HTML page)."""

    log: str
    cycles: int = 0
    verified: int = 0
    verifications: int = 0
    commands_compared: int = 0
    commands_differing: int = 0
    first_difference: dict | None = None
    time_in_mode_s: dict[str, float] = field(default_factory=dict)
    interventions: list[Intervention] = field(default_factory=list)
    faults: dict[str, int] = field(default_factory=dict)        # cycles with each fault raised
    inputs_rejected: int = 0
    cycle_ms_median: float = float("nan")     # this replay's wall time per cycle
    live_cycle_ms_median: float = float("nan")    # the live gateway's, from the log's GatewayStatus
    duration_s: float = 0.0
    distance_m: float = 0.0                   # the ego's path length, from the accepted ego states
    series: Series = field(default_factory=Series, repr=False)

    def as_dict(self) -> dict:
        d = asdict(self)
        del d["series"]
        d["verified_share"] = self.verified / self.verifications if self.verifications else None
        d["same_commands_as_recorded"] = self.commands_compared > 0 and self.commands_differing == 0
        return d


class ReplayError(ValueError):
    """A log that cannot be read (missing, an unknown format, corrupt)."""


def replay(log: str | Path, cfg: Config, tap: Callable[[str, object], None] | None = None) -> ReplayReport:
    """Replay ``log`` through a gateway configured by ``cfg`` (the live run's map, parameters and keys);
    ``tap`` gets the replaying gateway's diagnostics (as the Zenoh diagnostics would)."""
    try:
        msgs = list(can.LogReader(str(log)))
    except Exception as exc:  # noqa: BLE001 - each reader of python-can fails its own way on a bad file
        raise ReplayError(f"{log}: cannot read the log: {exc}") from exc
    dbc = Codec()
    out_ids = {dbc.by_name[n].frame_id for n in OUTPUTS}
    msgs = [m for m in msgs if not _own_sync(dbc, m)]
    steps = list(_steps(msgs, out_ids, dbc, cfg.period_s))
    if not steps:
        raise ReplayError(f"{log}: no gateway input or command in the log ({len(msgs)} frames)")
    report = ReplayReport(log=str(log))
    ch = f"fsgw-replay-{next(_channels)}"
    gw_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    feed = can.Bus(interface="virtual", channel=ch, receive_own_messages=False, ignore_config=True)
    now = [steps[0].t]                          # the live gateway started at its first cycle's time
    gw = Gateway(gw_bus, replace(cfg, budget_mode=BudgetMode.MODELLED), clock=lambda: now[0], diagnostics=tap)
    try:
        _run(msgs, steps, out_ids, gw, feed, now, report)
    finally:
        gw.close()
        feed.shutdown()
        gw_bus.shutdown()
    return report


def _compared(dbc: Codec, msgs: list[can.Message], out_ids: set[int]) -> list[tuple[str, dict]]:
    """A step's command and verified-trajectory frames as (message, signals), without the SecOC and E2E
    fields (the replaying gateway's own freshness values)."""
    out = []
    for m in msgs:
        name = dbc.by_id[m.arbitration_id].name if m.arbitration_id in dbc.by_id else None
        if name in COMPARED and _is_output(m, out_ids):
            sig = _signals(dbc, m)
            out.append((name, {k: v for k, v in sig.items() if k not in NOT_COMPARED} if sig else {"bad": True}))
    return out


def _own_sync(dbc: Codec, m: can.Message) -> bool:
    """The gateway's own FreshnessSync (a log recorded beside it has it as received too): not an input."""
    sync = dbc.by_name[SYNC_MESSAGE]
    return m.arbitration_id == sync.frame_id and (not m.is_rx or _signals(dbc, m).get("Node") == Node.FSGW.value)


def _is_output(m: can.Message, out_ids: set[int]) -> bool:
    return (not m.is_rx) or m.arbitration_id in out_ids


def _steps(msgs: list[can.Message], out_ids: set[int], dbc: Codec, period: float):
    """The log as replay steps (``Step``): at its recorded commands, or every period if it has none."""
    cmd_id = dbc.by_name["GatewayCommand"].frame_id
    cmds = [i for i, m in enumerate(msgs)
            if m.arbitration_id == cmd_id and _is_output(m, out_ids) and "TimestampMs" in _signals(dbc, m)]
    if cmds:
        wrap, last = 0, None
        for i, nxt in zip(cmds, cmds[1:] + [len(msgs)]):
            ms = int(_signals(dbc, msgs[i])["TimestampMs"])
            if last is not None and ms < last - 2 ** 31:     # the 32-bit millisecond stamp wrapped
                wrap += 2 ** 32
            last = ms
            yield Step(upto=_inputs_until(msgs, out_ids, i), t=(ms + wrap) / 1e3,
                       recorded=_compared(dbc, msgs[i:nxt], out_ids),
                       live_cycle_ms=_live_cycle_ms(dbc, msgs[i:nxt], out_ids))
        return
    inputs = [m for m in msgs if not _is_output(m, out_ids)]
    if not inputs:
        return
    t0, t_end = inputs[0].timestamp, inputs[-1].timestamp
    j = 0
    for k in range(int((t_end - t0) / period) + 1):
        t = t0 + k * period
        while j < len(msgs) and msgs[j].timestamp <= t + 1e-9:
            j += 1
        yield Step(upto=j, t=t)


def _live_cycle_ms(dbc: Codec, msgs: list[can.Message], out_ids: set[int]) -> float:
    """The compute time the live gateway reported for this step (its GatewayStatus CycleTimeUs) [ms]."""
    status_id = dbc.by_name["GatewayStatus"].frame_id
    for m in msgs:
        if m.arbitration_id == status_id and _is_output(m, out_ids) and "CycleTimeUs" in (sig := _signals(dbc, m)):
            return sig["CycleTimeUs"] / 1e3
    return math.nan


def _inputs_until(msgs: list[can.Message], out_ids: set[int], i: int) -> int:
    """The inputs recorded at or before the command at index i (a lock-step log stamps a cycle's frames
    with its time, so the ones drained after the command belong to it as well)."""
    t = msgs[i].timestamp
    j = i + 1
    while j < len(msgs) and msgs[j].timestamp <= t + 1e-9:
        j += 1
    return j


def _run(msgs, steps, out_ids, gw: Gateway, feed: can.BusABC, now: list[float], report: ReplayReport) -> None:
    sent = 0
    prev, t_prev, cycle_ms, why, ttr = None, None, [], "", math.nan
    for step in steps:
        for m in msgs[sent:step.upto]:
            if not _is_output(m, out_ids):
                feed.send(m)
        sent = max(sent, step.upto)
        now[0] = t = step.t
        gw.step(t)
        rec = gw.last_record
        replayed = _own_outputs(gw, feed)
        _count(report, rec, prev, t_prev, why, ttr)
        report.series.add(rec, step.live_cycle_ms)
        why = why if rec.adopted or not rec.reason else rec.reason
        ttr = rec.time_to_react if rec.adopted else ttr
        cycle_ms.append(rec.cycle_ms)
        if step.recorded is not None:
            _compare(report, t, step.recorded, replayed)
        prev, t_prev = rec, t
    report.inputs_rejected = sum(gw.stats.rejected.values())
    report.verified, report.verifications = gw.stats.verified, gw.stats.verifications
    report.cycle_ms_median = _median(cycle_ms)
    report.live_cycle_ms_median = _median([c for c in report.series.live_cycle_ms if math.isfinite(c)])


def _median(xs: list[float]) -> float:
    return sorted(xs)[len(xs) // 2] if xs else math.nan


def _own_outputs(gw: Gateway, feed: can.BusABC) -> list[tuple[str, dict]]:
    """The replaying gateway's frames of this step, read off the bus, as ``_compared`` gives them."""
    msgs = []
    while (m := feed.recv(timeout=0.0)) is not None:
        msgs.append(m)
    return _compared(gw.codec, msgs, {m.arbitration_id for m in msgs})


def _signals(dbc: Codec, m: can.Message) -> dict:
    """The frame's DBC signals, or {} for a frame that does not decode (a corrupt record)."""
    try:
        return dbc.by_id[m.arbitration_id].decode(bytes(m.data), decode_choices=False)
    except Exception:  # noqa: BLE001 - cantools raises several kinds on a malformed payload
        return {}


def _count(report: ReplayReport, rec, prev, t_prev: float | None, why: str, ttr: float) -> None:
    """One replayed cycle into the report (``prev``: the cycle before's record or None); ``why``: the latest
    reason a verification did not adopt, ``ttr``: the time-to-react of the trajectory in execution."""
    prev_mode = prev.mode if prev is not None else None
    report.cycles += 1
    if prev is not None and prev.ego and rec.ego:
        report.distance_m += math.hypot(rec.ego["x"] - prev.ego["x"], rec.ego["y"] - prev.ego["y"])
    if t_prev is not None:
        dt = rec.t - t_prev
        report.time_in_mode_s[prev_mode] = report.time_in_mode_s.get(prev_mode, 0.0) + dt
        report.duration_s += dt
    if rec.mode == "FAILSAFE" and prev_mode == "NOMINAL":
        report.interventions.append(Intervention(t=rec.t, reason=why, time_to_react=ttr))
    report.faults = dict(Counter(report.faults) + Counter(rec.faults))


def _compare(report: ReplayReport, t: float, recorded: list[tuple[str, dict]],
             replayed: list[tuple[str, dict]]) -> None:
    """One step's outputs: the same frames in the same order with the same values (a step differs if any
    command or verified-trajectory frame does)."""
    report.commands_compared += 1
    diff = _difference(recorded, replayed)
    if diff:
        report.commands_differing += 1
        if report.first_difference is None:
            report.first_difference = {"t": t, **diff}


def _difference(recorded: list[tuple[str, dict]], replayed: list[tuple[str, dict]]) -> dict:
    if [n for n, _ in recorded] != [n for n, _ in replayed]:
        return {"recorded_frames": [n for n, _ in recorded], "replayed_frames": [n for n, _ in replayed]}
    for (name, a), (_, b) in zip(recorded, replayed):
        bad = {k: [a[k], b.get(k)] for k in a if not _same(a[k], b.get(k))}
        if bad:
            return {"message": name, **bad}
    return {}


def _same(a: float, b: float) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isclose(a, b, abs_tol=1e-6))
