"""The interpreter's run-time settings a real-time cycle needs: a short GIL switch interval, the cyclic
garbage collector frozen and off after start-up, the collections each cycle runs after its work, and the
stop signals. (One BLAS thread is set by the package itself, before numpy loads.)"""

from __future__ import annotations

import gc
import signal
import sys
import threading
from collections.abc import Callable

GC_FULL_EVERY = 600       # cycles between the full collections a cycle runs after its work (30 s at 20 Hz)
SWITCH_INTERVAL_S = 0.001  # the control loop must get the GIL back quickly from the worker threads


def short_switch_interval() -> None:
    if sys.getswitchinterval() > SWITCH_INTERVAL_S:
        sys.setswitchinterval(SWITCH_INTERVAL_S)


def realtime_tuning() -> None:
    """What the service does once after start-up for a steadier cycle: collect, freeze every object alive
    so far (the map, lane tables, QP set-ups) out of the cyclic GC, and turn the automatic collector off:
    each cycle collects after its command and frames are out (``collect_after_cycle``), since an automatic
    full collection can land inside a verification and take tens of milliseconds."""
    gc.collect()
    gc.freeze()
    gc.disable()


def collect_after_cycle(cycle: int) -> None:
    """With the automatic collector off (``realtime_tuning``), the collection after cycle number ``cycle``:
    the young generation every cycle, the middle one every 10th, everything every GC_FULL_EVERY-th."""
    if gc.isenabled():
        return
    gc.collect(2 if cycle % GC_FULL_EVERY == 0 else 1 if cycle % 10 == 0 else 0)


def stop_on_signals(stop: threading.Event, first: Callable[[int], None] | None = None) -> None:
    """SIGTERM and SIGINT call ``first(signum)`` and set ``stop`` (when running on the main thread)."""
    def stopping(signum: int) -> None:
        if first is not None:
            first(signum)
        stop.set()

    def on_signal(signum, _frame) -> None:
        # the handler runs on the main thread between two bytecodes, possibly inside stop.wait() holding
        # the event's (non-reentrant) lock: setting it here can deadlock, a thread of its own cannot
        threading.Thread(target=stopping, args=(signum,), name="fsgw-signal", daemon=True).start()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
