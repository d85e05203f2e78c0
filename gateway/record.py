"""Recording of CAN traffic in python-can's log formats, chosen by the file's suffix (``.blf``, ``.asc``,
``.log`` candump, ``.csv``, ``.mf4`` where asammdf is installed), rotated by size and by recorded time:
``fsgw record`` on its own, and the service's ``[record]`` key (what the gateway receives and sends).

``RecordingBus`` wraps the gateway's bus as python-can's own wrappers do (``_recv_internal`` over the
inner bus): every frame received or sent goes to the recorder, sent ones with ``is_rx`` False."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import can

FORMATS = (".blf", ".asc", ".log", ".csv", ".mf4")


class RecordError(ValueError):
    """A recording that cannot be set up (an unknown format, a directory that cannot be written)."""


class RotatingRecorder(can.SizedRotatingLogger):
    """python-can's size-rotating logger, also rolled over after ``max_seconds`` of recorded time
    (0: never). The current file keeps the given name; finished ones get a timestamp and a count."""

    def __init__(self, path: str | Path, max_bytes: int = 0, max_seconds: float = 0.0) -> None:
        path = Path(path)
        if path.suffix.lower() not in FORMATS:
            raise RecordError(f"{path}: unknown log format {path.suffix!r}; use one of {', '.join(FORMATS)}")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            super().__init__(str(path), max_bytes=max_bytes)
        except (OSError, ImportError, ValueError) as exc:       # ImportError: .mf4 without asammdf
            raise RecordError(f"{path}: cannot record: {exc}") from exc
        self.max_seconds = max_seconds
        self._opened_at: float | None = None
        self._lock = threading.Lock()            # the receive thread and the cycle's sends both record
        self.count = 0

    def should_rollover(self, msg: can.Message) -> bool:
        if self._opened_at is None:
            self._opened_at = msg.timestamp
        by_time = self.max_seconds > 0 and msg.timestamp - self._opened_at >= self.max_seconds
        return by_time or super().should_rollover(msg)

    def do_rollover(self) -> None:
        super().do_rollover()
        self._opened_at = None

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            super().on_message_received(msg)
            self.count += 1

    def stop(self) -> None:
        with self._lock:
            super().stop()


class RecordingBus(can.BusABC):
    """The gateway's bus with every received and sent frame recorded (the recorder outlives a reopen).
    ``clock``: stamp the recorded frames with it (a lock-step run's simulated time) instead of the bus's."""

    def __init__(self, bus: can.BusABC, recorder: RotatingRecorder, clock: Callable[[], float] | None = None) -> None:
        self.inner = bus
        self.recorder = recorder
        self.clock = clock
        self.channel_info = f"recorded({getattr(bus, 'channel_info', '')})"
        super().__init__(channel=None)

    def _recv_internal(self, timeout: float | None):
        msg = self.inner.recv(timeout)
        if msg is not None:
            self.recorder.on_message_received(msg if self.clock is None else _copy(msg, self.clock(), True))
        return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.recorder.on_message_received(_copy(msg, time.time() if self.clock is None else self.clock(), False))

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def _copy(msg: can.Message, timestamp: float, is_rx: bool) -> can.Message:
    """The frame as it went, with the given stamp (a sent message may be reused and has no timestamp)."""
    return can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                       channel=msg.channel, dlc=msg.dlc, data=bytes(msg.data), is_fd=msg.is_fd,
                       is_rx=is_rx, bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator)


def record(bus: can.BusABC, recorder: RotatingRecorder, stop: threading.Event, duration: float | None = None) -> int:
    """Everything ``bus`` receives into ``recorder`` until ``stop`` or ``duration`` seconds; the count."""
    end = None if duration is None else time.monotonic() + duration
    while not stop.is_set() and (end is None or time.monotonic() < end):
        msg = bus.recv(timeout=0.1)
        if msg is not None:
            recorder.on_message_received(msg)
    return recorder.count
