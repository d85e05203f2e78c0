"""The service's scheduling priority for the simulator's real-time runs: the gateway's compute budget is
wall-clock there, so it runs at the priority systemd/fsgw.service gives the service (``Nice=-10``), ahead
of background load, as deployed. Without the permission to raise it, everything runs unchanged."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator

GATEWAY_NICE = -10              # as systemd/fsgw.service


def _permitted() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


def niced_command() -> list[str]:
    """The command prefix that runs a process at the service's priority (empty if not permitted)."""
    return ["nice", "-n", str(GATEWAY_NICE)] if _permitted() and shutil.which("nice") else []


@contextlib.contextmanager
def service_priority() -> Iterator[None]:
    """The calling thread, and the threads it starts meanwhile (Linux keeps a nice value per thread and
    new threads inherit it), at the service's priority; the old value restored on exit."""
    if not _permitted():
        yield
        return
    old = os.getpriority(os.PRIO_PROCESS, 0)
    os.setpriority(os.PRIO_PROCESS, 0, GATEWAY_NICE)
    try:
        yield
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, old)
