"""Cycle start times: a fixed period on the monotonic clock, phase-locked to the object lists.

The period never changes; only the phase moves, by at most ``max_step`` per cycle. When the object
lists arrive at the cycle's rate (the usual sensor-fusion cycle), the cycle start is pulled to
``offset`` after each list is complete, so the command follows the newest inputs instead of waiting up
to a period for the next cycle (or starting in the middle of a burst of frames that is still being
received). Without such inputs (none, another rate, too irregular) the phase stays where it is.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

ALIGN_HISTORY = 5          # completions looked at to decide that the lists come at the cycle's rate
RATE_TOLERANCE = 0.2       # ... each gap within 20 % of the period


@dataclass
class CycleScheduler:
    """Start times t_k = t_0 + k * period + phase, with the phase following the object lists."""

    period: float
    start: float
    offset: float = 0.001            # cycle start after the object list is complete [s]
    max_step: float = 0.002          # largest phase change per cycle [s] (keeps the command jitter small)
    align: bool = True
    next_t: float = field(init=False)
    completions: deque = field(init=False)

    def __post_init__(self) -> None:
        self.next_t = self.start
        self.completions = deque(maxlen=ALIGN_HISTORY)

    def object_list_complete(self, t: float) -> None:
        """An object list was completely received at ``t`` (gateway clock)."""
        self.completions.append(t)

    def phase_error(self) -> float:
        """How far the next start should move (wrapped into (-period/2, period/2]); 0 when the object
        lists do not come at the cycle's rate."""
        c = list(self.completions)
        if not self.align or len(c) < ALIGN_HISTORY:
            return 0.0
        gaps = [b - a for a, b in zip(c, c[1:])]
        if any(abs(g - self.period) > RATE_TOLERANCE * self.period for g in gaps):
            return 0.0
        target = c[-1] + self.offset
        e = math.remainder(target - self.next_t, self.period)
        return e

    def advance(self, now: float) -> float:
        """After a cycle: the next start time. A loop that fell behind by a whole period restarts from now."""
        self.next_t += self.period
        e = self.phase_error()
        self.next_t += max(-self.max_step, min(self.max_step, e))
        if now - self.next_t > self.period:
            self.next_t = now
        return self.next_t
