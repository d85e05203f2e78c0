"""The gateway's bus: reading it (in the cycle, or on a receiver thread of its own), and reopening an
interface that failed (BUS_ERROR raised, the transmitter moved to the new bus)."""

from __future__ import annotations

import logging
import threading
from typing import Callable

import can

from .faults import Fault, FaultBook
from .records import Stats
from .tx import Transmitter

log = logging.getLogger("fsgw")


class BusLink:
    """One bus and how frames get from it to ``on_frame(msg, now)``. ``lock`` guards the receive state
    shared with the cycle; ``bus_factory`` opens a new bus after a receive error (None: keep the old)."""

    def __init__(self, bus: can.BusABC, tx: Transmitter, faults: FaultBook, stats: Stats,
                 on_frame: Callable[[can.Message, float], None], clock: Callable[[], float],
                 lock: threading.RLock, bus_factory: Callable[[], can.BusABC] | None = None) -> None:
        self.bus = bus
        self.tx = tx
        self.fault_book = faults
        self.on_frame = on_frame
        self.clock = clock
        self.lock = lock
        self.bus_factory = bus_factory
        self.stats = stats
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def receiving(self) -> bool:
        """A receiver thread reads the bus (a cycle must not read it as well)."""
        return self._thread is not None

    def flush(self) -> int:
        """Discard the frames queued so far (their age is unknown); how many."""
        n = 0
        try:
            while n < 100000 and self.bus.recv(timeout=0.0) is not None:
                n += 1
        except (can.CanError, OSError, ValueError):
            pass
        return n

    def drain(self, now: float, limit: int) -> None:
        """Read up to ``limit`` frames waiting (a full socket buffer drops the newest: never fall behind)."""
        for _ in range(limit):
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self._receive_failed(exc, now)
                return
            if msg is None:
                return
            self.stats.frames += 1
            self.on_frame(msg, now)

    def start(self) -> None:
        """Read frames on a thread of their own as they arrive (frames keep their order)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="fsgw-rx", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        th, self._thread = self._thread, None
        if th is not None:
            self._stop.set()
            th.join(1.0)

    def _loop(self) -> None:
        while not self._stop.is_set():
            bus = self.bus
            try:
                msg = bus.recv(timeout=0.05)
            except (can.CanError, OSError, ValueError) as exc:
                with self.lock:
                    if bus is self.bus:                   # not reopened meanwhile
                        self._receive_failed(exc, self.clock())
                self._stop.wait(0.05)                     # a dead interface: retry at 20 Hz, not in a spin
                continue
            if msg is None:
                continue
            with self.lock:
                self.stats.frames += 1
                self.on_frame(msg, self.clock())

    def _receive_failed(self, exc: Exception, now: float) -> None:
        """A receive error: BUS_ERROR, and reopen the interface (it may be gone)."""
        self.fault_book.raise_fault(Fault.BUS_ERROR, now)
        log.warning("bus receive failed: %s", exc)
        self._reopen()

    def _reopen(self) -> None:
        if self.bus_factory is None:
            return
        try:
            self.bus.shutdown()
        except Exception:  # noqa: BLE001 - the old bus is dead anyway
            pass
        try:
            self.bus = self.bus_factory()
            self.tx.bus = self.bus
            log.warning("bus reopened")
        except Exception as exc:  # noqa: BLE001
            log.error("bus reopen failed: %s", exc)
