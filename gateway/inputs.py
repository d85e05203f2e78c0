"""The gateway's CAN inputs: one table of the input messages (timeout and what an accepted frame does),
consumed by one generic receive path (``Inputs.on_frame``: transport checks, decode with CRC/DLC/range/
SecOC, counter, sender clock, then the message's own acceptance), the latest valid inputs it keeps, and
their staleness (``Inputs.stale``, from the same table). A new input is one row of ``INPUTS`` and one
acceptance method."""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import can

from .assembly import Assembled, Assembler
from .codec import Codec, DecodeError, Decoded
from .config import Config
from .faults import CHECK_FAULTS, Fault, FaultBook
from .freshness import Freshness
from .rx import RxState
from .secoc import SYNC_MESSAGE
from .tx import Transmitter

log = logging.getLogger("fsgw")


@dataclass(frozen=True)
class InputSpec:
    """One input message: the config field of its timeout, its acceptance (False: rejected by it), the
    fault its stream raises when stale, and the arrival time of the stream's latest valid value (None:
    none yet): the stream is stale when that is older than the timeout or the message's checks invalidated it."""

    message: str
    timeout: Callable[[Config], float]
    accept: Callable[["Inputs", Decoded, float], bool]
    stale_fault: Fault
    latest: Callable[["Inputs"], float | None]


class Inputs:
    """The receive state: per-message checks, the object list and intended trajectory assemblers, and the
    latest valid ego state, object list and intended trajectory with their arrival times."""

    def __init__(self, config: Config, codec: Codec, tx: Transmitter, faults: FaultBook, rejected: Counter,
                 on_object_list: Callable[[float], None]) -> None:
        self.cfg = config
        self.codec = codec
        self.tx = tx
        self.fault_book = faults
        self.rejected = rejected
        self.on_object_list = on_object_list
        self.rx = {s.message: RxState(s.message, s.timeout(config)) for s in INPUTS}
        self.objects_asm = Assembler("ListId", "NumObjects", "ObjIndex")
        self.traj_asm = Assembler("TrajId", "NumPoints", "PointIndex")
        self.ego: Decoded | None = None
        self.objects: Assembled | None = None
        self.intended: Assembled | None = None

    def _reject(self, why: str, now: float, fault: Fault | None = None) -> None:
        self.rejected[why] += 1
        if fault is not None:
            self.fault_book.raise_fault(fault, now)

    def on_frame(self, msg: can.Message, now: float) -> None:
        """One received frame through every receive check; an accepted input updates the state."""
        d = self._decoded(msg, now)
        if d is None or d.name == SYNC_MESSAGE:              # a sync is taken by the codec's SecOC
            return
        spec, st = SPECS.get(d.name), self.rx.get(d.name)
        if spec is None:                                     # a valid message that is not an input of ours
            self._reject("not_an_input", now)
            return
        if not st.check_counter(d.counter):
            self._reject("counter", now, Fault.E2E_ERROR)
            return
        if "TimestampMs" in d.signals and not self._fresh(st, d, now):
            return
        if spec.accept(self, d, now):
            st.last = d

    def _decoded(self, msg: can.Message, now: float) -> Decoded | None:
        """The frame decoded and checked by the codec, or None (counted, its fault raised)."""
        if msg.is_error_frame:
            self._reject("error_frame", now, Fault.BUS_ERROR)
            return None
        if msg.arbitration_id not in self.codec.by_id or msg.is_extended_id:   # cheap: floods are foreign
            self._reject("unknown_id", now)
            return None
        if self.tx.is_echo(msg):
            return None                                      # our own frame echoed by the transport
        if self.tx.is_own(msg):
            self._reject("tx_conflict", now, Fault.TX_CONFLICT)
            return None
        try:
            return self.codec.decode(msg, now)
        except DecodeError as exc:
            self._reject(exc.kind.value, now, CHECK_FAULTS.get(exc.kind))
            log.debug("rejected frame: %s", exc)
            return None

    def _fresh(self, st: RxState, d: Decoded, now: float) -> bool:
        """The frame's sender timestamp fits its sender's clock (held-back frames and clock jumps rejected,
        a confirmed new clock flagged)."""
        verdict = st.check_delay(d.signals["TimestampMs"], now, self.cfg.max_delay_s)
        if verdict is Freshness.LATE:
            self._reject("late", now, Fault.E2E_ERROR)
        elif verdict is Freshness.JUMP:
            self._reject("clock_jump", now, Fault.CLOCK_JUMP)
        elif verdict is Freshness.RESYNC:
            self.fault_book.raise_fault(Fault.CLOCK_JUMP, now)
            log.warning("%s: the sender's clock jumped; following its new clock", d.name)
        return verdict in (Freshness.FRESH, Freshness.RESYNC)

    # ------------------------------------------------------------------ acceptance per message
    def _accept_ego(self, d: Decoded, now: float) -> bool:
        if self.ego is not None and not _advances(self.ego.signals["TimestampMs"], d.signals["TimestampMs"]):
            self._reject("timestamp", now)
            return False
        if self._implausible(d, now):
            return False
        self.ego = d
        return True

    def _implausible(self, d: Decoded, now: float) -> bool:
        """An EgoState the vehicle cannot have reached since the last accepted one (gateway/plausibility.py):
        rejected, counted and flagged."""
        if self.ego is None or now - self.ego.arrival > self.cfg.plausibility.reanchor_after:
            return False
        why = self.cfg.plausibility.implausible_frame(self.ego.signals, d.signals)
        if why is None:
            return False
        self._reject("implausible", now, Fault.EGO_IMPLAUSIBLE)
        log.warning("EgoState rejected as implausible: %s", why)
        return True

    def _accept_object_header(self, d: Decoded, now: float) -> bool:
        self.objects_asm.on_header(d)
        self._objects_done(self.objects_asm.empty_list(), now)
        return True

    def _accept_object(self, d: Decoded, now: float) -> bool:
        self._objects_done(self.objects_asm.on_item(d), now)
        return True

    def _objects_done(self, done: Assembled | None, now: float) -> None:
        if done is not None:
            self.objects = done
            self.on_object_list(now)

    def _accept_traj_header(self, d: Decoded, now: float) -> bool:
        self.traj_asm.on_header(d)
        return True

    def _accept_traj_point(self, d: Decoded, now: float) -> bool:
        done = self.traj_asm.on_item(d)
        if done is not None:
            self.intended = done
        return True

    # ------------------------------------------------------------------ the state a cycle reads
    def expire(self, now: float) -> None:
        """Drop partly assembled lists older than a period (their rest is lost)."""
        self.objects_asm.expire(now, self.cfg.period_s)
        self.traj_asm.expire(now, self.cfg.period_s)

    def stale(self, now: float) -> Fault:
        """EGO_STALE, OBJECTS_STALE and TRAJ_STALE as they hold at ``now``."""
        out = Fault(0)
        for spec in INPUTS:
            st, arrival = self.rx[spec.message], spec.latest(self)
            if st.invalid or arrival is None or now - arrival > st.timeout:
                out |= spec.stale_fault
        return out

    def ego_now(self, now: float) -> tuple[float, float, float, float] | None:
        """x, y, yaw, v of the latest valid ego state, if not stale (the command law's feedback)."""
        if self.ego is None or self.rx["EgoState"].stale(now):
            return None
        e = self.ego.signals
        return e["PosX"], e["PosY"], e["Yaw"], e["Speed"]

    def intended_id(self) -> int:
        return int(self.intended.header.signals["TrajId"]) if self.intended else -1

    def ages_ms(self, now: float) -> dict[str, float | None]:
        """Each input's age [ms] (None: never received)."""
        return {k: (s.age(now) * 1e3 if s.last is not None else None) for k, s in self.rx.items()}

    def errors(self) -> dict:
        """The counter and assembly error counts (the diagnostics status)."""
        return {"counter_errors": {k: dict(v.errors) for k, v in self.rx.items() if v.errors},
                "assembly_errors": {"objects": dict(self.objects_asm.errors), "trajectory": dict(self.traj_asm.errors)}}


def _ego_arrival(i: Inputs) -> float | None:
    return i.ego.arrival if i.ego is not None else None


def _objects_arrival(i: Inputs) -> float | None:
    return i.objects.header.arrival if i.objects is not None else None


def _intended_arrival(i: Inputs) -> float | None:
    return i.intended.header.arrival if i.intended is not None else None


INPUTS: tuple[InputSpec, ...] = (
    InputSpec(message="EgoState", timeout=lambda c: c.ego_timeout_s, accept=Inputs._accept_ego,
              stale_fault=Fault.EGO_STALE, latest=_ego_arrival),
    InputSpec(message="ObjectListHeader", timeout=lambda c: c.objects_timeout_s, accept=Inputs._accept_object_header,
              stale_fault=Fault.OBJECTS_STALE, latest=_objects_arrival),
    InputSpec(message="ObjectData", timeout=lambda c: c.objects_timeout_s, accept=Inputs._accept_object,
              stale_fault=Fault.OBJECTS_STALE, latest=_objects_arrival),
    InputSpec(message="IntendedTrajHeader", timeout=lambda c: c.traj_timeout_s, accept=Inputs._accept_traj_header,
              stale_fault=Fault.TRAJ_STALE, latest=_intended_arrival),
    InputSpec(message="IntendedTrajPoint", timeout=lambda c: c.traj_timeout_s, accept=Inputs._accept_traj_point,
              stale_fault=Fault.TRAJ_STALE, latest=_intended_arrival),
)
SPECS = {s.message: s for s in INPUTS}


def _advances(prev: float, new: float) -> bool:
    """``new`` is after ``prev`` on the 32-bit millisecond clock (wrap-around included)."""
    diff = (int(new) - int(prev)) % 2 ** 32
    return 0 < diff < 2 ** 31
