"""Diagnostics taps ``(kind, payload) -> None`` called at the end of every cycle: run one on its own thread
(the control loop only enqueues), and call several."""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any, Callable, Iterator

log = logging.getLogger("fsgw.taps")
Tap = Callable[[str, Any], None]


class DropOldest:
    """A bounded queue that never blocks its producer (the control loop): when full, the oldest item goes,
    counted in ``dropped``; the consumer thread waits for items and drains them."""

    def __init__(self, maxlen: int) -> None:
        self.items: deque = deque(maxlen=maxlen)
        self.dropped = 0
        self._wake = threading.Event()

    def __len__(self) -> int:
        return len(self.items)

    def put(self, item: Any) -> None:
        if len(self.items) == self.items.maxlen:
            self.dropped += 1
        self.items.append(item)
        self._wake.set()

    def wake(self) -> None:
        self._wake.set()

    def wait(self, timeout: float) -> None:
        """Until an item is put (or ``wake``), at most ``timeout`` [s]."""
        self._wake.wait(timeout)
        self._wake.clear()

    def drain(self) -> Iterator[Any]:
        while self.items:
            yield self.items.popleft()


class QueuedTap:
    """``fn`` on its own thread behind a bounded drop-oldest queue (``dropped`` counts what it lost)."""

    def __init__(self, fn: Tap, maxlen: int = 256, name: str = "fsgw-tap") -> None:
        self.fn = fn
        self.queue = DropOldest(maxlen)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        return self.queue.dropped

    def __call__(self, kind: str, payload: Any) -> None:
        self.queue.put((kind, payload))

    def _run(self) -> None:
        while not self._stop.is_set() or self.queue:
            self.queue.wait(0.2)
            for kind, payload in self.queue.drain():
                try:
                    self.fn(kind, payload)
                except Exception:  # noqa: BLE001 - a viewer's tap must never take the gateway down
                    log.exception("diagnostics tap failed on %s", kind)

    def close(self, timeout: float = 2.0) -> None:
        """Deliver what is queued, then stop."""
        self._stop.set()
        self.queue.wake()
        self._thread.join(timeout)


def fan_out(*taps: Tap | None) -> Tap | None:
    """One tap calling every given one (None if there is none)."""
    live = [t for t in taps if t is not None]
    if len(live) <= 1:
        return live[0] if live else None

    def tap(kind: str, payload: Any) -> None:
        for t in live:
            t(kind, payload)

    return tap
