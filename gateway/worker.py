"""The verification of a cycle within its compute budget: charged by the verifier's work model and waited
for (lock-step, the same on any machine), or on a worker thread until a wall-clock deadline; a result
that comes too late is discarded in a later cycle and its timing kept (``late``)."""

from __future__ import annotations

import concurrent.futures as cf
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

from verifier import Scene, Verdict, Verifier
from verifier.budget import ModelledBudget, verification_seconds

from .config import BudgetMode, Config
from .faults import Fault, FaultBook
from .records import Stats

log = logging.getLogger("fsgw")

@dataclass(frozen=True)
class DeadlineBudget:
    """The verifier's compute budget (verifier.ComputeBudget): seconds left until ``deadline``
    (time.perf_counter). The verifier stops its search there and returns the best result so far."""

    deadline: float

    def remaining(self) -> float:
        return self.deadline - time.perf_counter()


@dataclass(frozen=True)
class LateVerification:
    """A verification that missed its budget: its wall time against the CPU time its thread got. A thread
    that did not get the CPU (preempted, or its vCPU stolen by the host) shows wall >> CPU; a thread that
    ran slowly shows both high."""

    cycle: int
    wall_ms: float
    thread_cpu_ms: float
    stages_ms: dict


class VerifyWorker:
    """Runs ``verifier`` on a cycle's scene within ``config.budget_s``; ``lock`` (the receive state's) is
    released while the cycle waits, so that the receiver goes on."""

    def __init__(self, verifier: Verifier, config: Config, faults: FaultBook, stats: Stats,
                 lock: threading.RLock) -> None:
        self.verifier = verifier
        self.cfg = config
        self.fault_book = faults
        self.stats = stats
        self.lock = lock
        self.pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="fsgw-verify")
        self.pending: cf.Future | None = None
        self.late: deque[LateVerification] = deque(maxlen=64)     # the latest discarded late results
        self._pending_cycle = 0

    def busy(self) -> bool:
        """A late verification is still running (this cycle cannot start one)."""
        return self.pending is not None and not self.pending.done()

    def collect_late(self) -> dict:
        """Discard a late result that has finished, keeping where its time went; its stage times [ms]."""
        if self.pending is None:
            return {}
        late, self.pending = self.pending, None
        try:
            v, cpu_s, wall_s = late.result(timeout=0)
        except Exception as exc:  # noqa: BLE001 - the verifier never raises; be safe anyway
            log.warning("late verification failed: %r", exc)
            return {}
        stages = {k: round(x, 1) for k, x in v.timings_ms.items()}
        self.late.append(LateVerification(cycle=self._pending_cycle, wall_ms=wall_s * 1e3,
                                          thread_cpu_ms=cpu_s * 1e3, stages_ms=stages))
        log.warning("late verification discarded: %s; stages %s; its thread got %.1f ms of CPU in %.1f ms",
                    v.reason, stages, cpu_s * 1e3, wall_s * 1e3)
        return stages

    def verify(self, scene: Scene, t_start: float, now: float) -> tuple[Verdict | None, str]:
        """The verdict on ``scene`` within the budget of the cycle that started at ``t_start``
        (time.perf_counter), or None and why not."""
        usable = verification_seconds(self.cfg.budget_s)
        try:
            if self.cfg.budget_mode == BudgetMode.MODELLED:
                verdict = self.verifier.verify(scene, budget=ModelledBudget(usable))
                return verdict, verdict.reason
            fut = self.pool.submit(self._timed, scene, DeadlineBudget(t_start + usable))
            remaining = self.cfg.budget_s - (time.perf_counter() - t_start)
            self.lock.release()
            try:
                verdict, _, _ = fut.result(timeout=max(remaining, 0.0))
            finally:
                self.lock.acquire()
        except cf.TimeoutError:
            self.pending, self._pending_cycle = fut, self.stats.cycles
            self.stats.deadline_misses += 1
            self.fault_book.raise_fault(Fault.DEADLINE_MISS, now)
            return None, "verification missed the compute budget"
        except Exception as exc:  # noqa: BLE001 - the verifier never raises; be safe anyway
            self.fault_book.raise_fault(Fault.SOLVER_FAILURE, now)
            return None, f"verifier crashed: {exc!r}"
        return verdict, verdict.reason

    def _timed(self, scene: Scene, budget: DeadlineBudget) -> tuple[Verdict, float, float]:
        """The verifier on the worker thread, with the CPU time that thread got and the wall time [s]."""
        c0, w0 = time.thread_time(), time.perf_counter()
        verdict = self.verifier.verify(scene, budget=budget)
        return verdict, time.thread_time() - c0, time.perf_counter() - w0

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
