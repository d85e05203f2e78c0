"""Solutions of earlier fail-safe starts, recalled for a later start (pure state, no clock: times are the
caller's). Consecutive cycles and neighbouring time-to-react candidates differ by a few steps, so the same
manoeuvre's last solution, shifted by those steps, is a good start for the next QP."""

from __future__ import annotations

from typing import Any, Hashable, Sequence

import numpy as np


class StartMemory:
    """Per key, the last ``capacity`` (start time, solution) pairs; ``recall`` gives the one whose start
    lies the fewest whole steps (0 <= shift < ``horizon``) before the asked start."""

    def __init__(self, capacity: int, horizon: int) -> None:
        self.capacity = capacity
        self.horizon = horizon
        self._mem: dict[Hashable, list[tuple[float, Any]]] = {}

    def remember(self, key: Hashable, t_start: float, solution: Any) -> None:
        """Keep ``solution`` for ``t_start`` (replacing one of the same start)."""
        mem = [e for e in self._mem.get(key, ()) if abs(e[0] - t_start) > 1e-9]
        mem.append((t_start, solution))
        self._mem[key] = mem[-self.capacity:]

    def recall(self, key: Hashable, t_start: float, dt: float) -> tuple[Any, int] | None:
        """(solution, shift in steps) of the nearest earlier start of ``key``, or None."""
        best = None
        for t_prev, sol in self._mem.get(key, ()):
            shift = int(round((t_start - t_prev) / dt))
            if 0 <= shift < self.horizon and (best is None or shift < best[1]):
                best = (sol, shift)
        return best


def shifted_steps(v: np.ndarray, steps: int, widths: Sequence[int], shift: int) -> np.ndarray:
    """``v`` (a QP's variables or multipliers) moved ``shift`` steps earlier, its last step repeated: ``v``
    begins with step-major blocks of ``steps`` x ``widths[i]`` entries; what follows them is kept as is."""
    idx = np.minimum(np.arange(steps) + max(int(shift), 0), steps - 1)
    parts, at = [], 0
    for w in widths:
        parts.append(v[at:at + steps * w].reshape(steps, w)[idx].ravel())
        at += steps * w
    parts.append(v[at:])
    return np.concatenate(parts)
