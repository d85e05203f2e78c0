"""How late a frame is, by its sender's own timestamp, with an estimate of the sender's clock that no single
frame or short burst can poison.

The offset between the sender's clock and ours (arrival - sender time) is a low quantile of the offsets of
the frames accepted in the last ``WINDOW_S``, not their minimum: a frame claiming to be from the future
cannot move it. A frame later than that offset plus ``max_delay`` was held back (LATE); one that does not
fit the sender's clock in either direction by more than ``max_delay`` is a clock jump or a forgery
(JUMP, rejected). A jump is believed only when the frames after it keep to the new clock for ``CONFIRM_S``
(at least ``CONFIRM_FRAMES`` frames) and, for a jump that makes the frames look older, when they kept
arriving at their rate (a stream held back stops first; a sender whose clock jumps does not), or after the
stream was silent for ``RESTART_S`` (the sender restarted). Then the estimate starts over from the new
clock (RESYNC, accepted and flagged).
"""

from __future__ import annotations

import bisect
import enum
from collections import deque
from dataclasses import dataclass, field

WINDOW_S = 10.0         # [s] accepted frames the offset is estimated from
QUANTILE = 0.1          # the offset: this quantile of their offsets (a burst of fewer frames cannot move it)
CONFIRM_S = 0.5         # [s] frames on a new clock before it is believed ...
CONFIRM_FRAMES = 3      # ... and at least this many
RESTART_S = 2.0         # [s] silence after which a sender may come back on another clock (a restart)


class Freshness(enum.Enum):
    FRESH = "fresh"
    LATE = "late"               # held back: later than the sender's clock allows
    JUMP = "jump"               # does not fit the sender's clock: rejected until a new clock is confirmed
    RESYNC = "resync"           # the first frame on a confirmed new clock: accepted


@dataclass
class SenderClock:
    """One sender's clock as seen from ours."""

    _window: deque = field(default_factory=deque)         # (arrival, offset) of accepted frames
    _sorted: list = field(default_factory=list)            # their offsets, sorted
    _candidate: list = field(default_factory=list)         # (arrival, offset) of frames on another clock
    _onset_regular: bool | None = None                     # the first frame off the clock came at its rate
    _last_arrival: float | None = None
    jumps: int = 0                                         # new clocks believed

    def check(self, sender_s: float, now: float, max_delay: float) -> Freshness:
        lat = now - sender_s
        gap = None if self._last_arrival is None else now - self._last_arrival
        self._last_arrival = now
        self._forget(now)
        if not self._sorted or abs(lat - self._offset()) <= max_delay:
            self._candidate.clear()
            self._onset_regular = None
            self._accept(now, lat)
            return Freshness.FRESH
        return self._off_clock(now, lat, gap, max_delay)

    def _off_clock(self, now: float, lat: float, gap: float | None, max_delay: float) -> Freshness:
        """A frame off the sender's clock: held back in transit, or on a new clock (confirmed by the next)."""
        older = lat > self._offset()
        if self._onset_regular is None:
            self._onset_regular = gap is None or gap <= max_delay or gap >= RESTART_S
        c = self._candidate
        if c and abs(lat - c[0][1]) <= max_delay:
            c.append((now, lat))
        else:
            c[:] = [(now, lat)]
        if older and not self._onset_regular:      # it stopped, then came late: held back, never a new clock
            return Freshness.LATE
        if len(c) >= CONFIRM_FRAMES and now - c[0][0] >= CONFIRM_S:
            self._resync(c)
            return Freshness.RESYNC
        return Freshness.LATE if older else Freshness.JUMP

    def _resync(self, frames: list) -> None:
        self._window.clear()
        self._sorted.clear()
        for t, o in frames:
            self._accept(t, o)
        frames.clear()
        self._onset_regular = None
        self.jumps += 1

    def _offset(self) -> float:
        return self._sorted[int(QUANTILE * (len(self._sorted) - 1))]

    def _accept(self, now: float, lat: float) -> None:
        self._window.append((now, lat))
        bisect.insort(self._sorted, lat)

    def _forget(self, now: float) -> None:
        while len(self._window) > 1 and now - self._window[0][0] > WINDOW_S:
            _, old = self._window.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, old)]
