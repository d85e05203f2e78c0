"""sd_notify without a library: READY=1, WATCHDOG=1 (from the control loop only), STATUS=, STOPPING=1."""

from __future__ import annotations

import os
import socket


class Notifier:
    """No-op unless $NOTIFY_SOCKET is set (abstract sockets start with '@')."""

    def __init__(self, path: str | None = None) -> None:
        self.path = path if path is not None else os.environ.get("NOTIFY_SOCKET")
        self.sock = None
        if self.path:
            addr = "\0" + self.path[1:] if self.path.startswith("@") else self.path
            self.addr = addr
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self.sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def send(self, text: str) -> None:
        if self.sock is None:
            return
        try:
            self.sock.sendto(text.encode(), self.addr)
        except OSError:
            pass                                   # systemd gone or socket full: never block the cycle

    def ready(self, status: str = "") -> None:
        self.send("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self) -> None:
        self.send("WATCHDOG=1")

    def status(self, text: str) -> None:
        self.send(f"STATUS={text}")

    def stopping(self) -> None:
        self.send("STOPPING=1")

    def watchdog_interval(self) -> float | None:
        """Half of $WATCHDOG_USEC in seconds (how often to ping), if systemd asked for a watchdog."""
        usec = os.environ.get("WATCHDOG_USEC")
        try:
            return int(usec) / 2e6 if usec else None
        except ValueError:
            return None
