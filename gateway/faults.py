"""The gateway's faults (GatewayStatus.FaultFlags) and the book of event faults raised for a hold time."""

from __future__ import annotations

import enum
import math

from .codec import Check

FAULT_HOLD_S = 1.0        # an event fault (E2E, range, deadline, bus, conflict) stays raised this long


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


class FaultBook:
    """Event faults, each raised until a time: the union of those still held at ``now`` is ``held(now)``."""

    def __init__(self) -> None:
        self.until: dict[Fault, float] = {}

    def raise_fault(self, f: Fault, now: float, hold: float = FAULT_HOLD_S) -> None:
        self.until[f] = max(self.until.get(f, -math.inf), now + hold)

    def held(self, now: float) -> Fault:
        out = Fault(0)
        for f, until in self.until.items():
            if until >= now:
                out |= f
        return out


def names(f: Fault) -> list[str]:
    """The names of the faults in ``f``, in flag order (the diagnostics' form)."""
    return [x.name for x in Fault if x in f]
