"""Receive checks per message (opendbc style): counter continuity with a saturating error score,
timeouts, and the latest valid value with its arrival time on the gateway's monotonic clock."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from .codec import Decoded
from .freshness import Freshness, SenderClock

SCORE_LIMIT = 3        # counter errors that invalidate a message until it recovers (score back to 0)


@dataclass
class RxState:
    """One received message stream."""

    name: str
    timeout: float                     # s without a valid frame -> stale
    last_counter: int | None = None
    score: int = 0
    invalid: bool = False              # latched at SCORE_LIMIT, cleared when the score is back to 0
    last: Decoded | None = None
    errors: Counter = field(default_factory=Counter)
    clock: SenderClock = field(default_factory=SenderClock)      # the sender's clock, by its timestamps

    def check_delay(self, sender_ms: float, now: float, max_delay: float) -> Freshness:
        """How the frame's sender timestamp fits the sender's clock (gateway/freshness.py); LATE and JUMP
        frames are counted here and must not be used."""
        verdict = self.clock.check((int(sender_ms) & 0xFFFFFFFF) / 1000.0, now, max_delay)
        if verdict is Freshness.LATE:
            self.errors["late"] += 1
        elif verdict is Freshness.JUMP:
            self.errors["clock_jump"] += 1
        elif verdict is Freshness.RESYNC:
            self.errors["clock_resync"] += 1
        return verdict

    def check_counter(self, counter: int) -> bool:
        """True if a frame with this counter may be used (the expected one, or one frame lost)."""
        if self.last_counter is None:
            self.last_counter = counter
            return not self.invalid
        step = (counter - self.last_counter) % 16
        self.last_counter = counter
        if step == 1:
            self.score = max(0, self.score - 1)
            if self.score == 0:
                self.invalid = False
            return not self.invalid
        if step == 2:                  # a single lost frame is tolerated
            self.score = min(SCORE_LIMIT, self.score + 1)
            self.errors["counter_skip"] += 1
        else:                          # repeated (replay) or jump: reject this frame
            self.score = min(SCORE_LIMIT, self.score + 1)
            self.errors["counter_repeat" if step == 0 else "counter_jump"] += 1
            if self.score >= SCORE_LIMIT:
                self.invalid = True
            return False
        if self.score >= SCORE_LIMIT:
            self.invalid = True
        return not self.invalid

    def age(self, now: float) -> float:
        return float("inf") if self.last is None else now - self.last.arrival

    def stale(self, now: float) -> bool:
        return self.invalid or self.age(now) > self.timeout
