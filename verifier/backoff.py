"""Exponential back-off of an expensive attempt that keeps failing (pure state, no clock: it counts calls).

Used where a costly try usually pays but, once it has failed, tends to fail again for a while: the direct
polish of a QP (qp/checked.py) and the full time limit of an evasive manoeuvre's longitudinal QP (failsafe/planner.py).
"""

from __future__ import annotations


class Backoff:
    """After the k-th failure in a row, the next ``first * 2**min(k-1, max_doublings)`` asks say "not now";
    a success starts over. ``first`` = 0: always try."""

    __slots__ = ("first", "max_doublings", "_pause", "_level")

    def __init__(self, first: int, max_doublings: int) -> None:
        self.first = first
        self.max_doublings = max_doublings
        self._pause = 0          # asks left that say "not now"
        self._level = 0          # doublings of the next pause

    def ready(self) -> bool:
        """Whether to try now (an ask during a pause uses it up)."""
        if self._pause > 0:
            self._pause -= 1
            return False
        return True

    def failed(self) -> None:
        """The try failed: pause, twice as long as the last pause (up to the cap)."""
        self._pause = self.first << self._level
        self._level = min(self._level + 1, self.max_doublings)

    def succeeded(self) -> None:
        self._pause = 0
        self._level = 0
