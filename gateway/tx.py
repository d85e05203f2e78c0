"""Transmit side: only the gateway's own message IDs, each with its counter and CRC; detection of another
node sending one of those IDs (TX_CONFLICT)."""

from __future__ import annotations

from collections import Counter, deque
from typing import Mapping

import can

from .codec import Codec
from .secoc import SYNC_MESSAGE, SYNC_PERIOD_S, Node

OWN_MESSAGES = ("GatewayCommand", "VerifiedTrajHeader", "VerifiedTrajPoint", "GatewayStatus")


class Transmitter:
    """Sends from the control loop (never the kernel's cyclic sender: it would keep going if we hang)."""

    def __init__(self, bus: can.BusABC, codec: Codec) -> None:
        self.bus = bus
        self.codec = codec
        self.counters = {name: 0 for name in OWN_MESSAGES}
        self.own_ids = frozenset(codec.by_name[n].frame_id for n in OWN_MESSAGES)
        self.sent: Counter = Counter()
        self.errors: Counter = Counter()
        self._recent: deque = deque(maxlen=256)     # (id, payload) of what we sent: transports that echo
        self._recent_set: Counter = Counter()
        self._sync_counter = 0
        self._last_sync = -float("inf")

    def send(self, name: str, signals: Mapping[str, float]) -> bool:
        if name not in self.counters:
            raise ValueError(f"{name} is not one of the gateway's own messages (TX whitelist)")
        msg = self.codec.encode(name, signals, self.counters[name])
        if msg.arbitration_id not in self.own_ids:          # defence in depth: the whitelist by ID
            raise ValueError(f"frame id 0x{msg.arbitration_id:x} not whitelisted")
        try:
            self.bus.send(msg, timeout=0.005)
        except (can.CanError, OSError, ValueError) as exc:   # ValueError: a closed socket (interface gone)
            self.errors[type(exc).__name__] += 1
            return False
        self.counters[name] = (self.counters[name] + 1) % 16
        self._sent(name, msg)
        return True

    def sync_freshness(self, now: float) -> bool:
        """The gateway's FreshnessSync (with SecOC), before its first frame and then every SYNC_PERIOD_S."""
        if self.codec.secoc is None or now - self._last_sync < SYNC_PERIOD_S:
            return False
        msg = self.codec.encode_sync(Node.FSGW, self._sync_counter)
        try:
            self.bus.send(msg, timeout=0.005)
        except (can.CanError, OSError, ValueError) as exc:
            self.errors[type(exc).__name__] += 1
            return False
        self._last_sync = now
        self._sync_counter = (self._sync_counter + 1) % 16
        self._sent(SYNC_MESSAGE, msg)
        return True

    def resync(self) -> None:
        """Send the FreshnessSync with the next cycle (a receiver joined that has not seen one)."""
        self._last_sync = -float("inf")

    def _sent(self, name: str, msg: can.Message) -> None:
        self.sent[name] += 1
        key = (msg.arbitration_id, bytes(msg.data))
        if len(self._recent) == self._recent.maxlen:
            old = self._recent[0]
            self._recent_set[old] -= 1
            if self._recent_set[old] <= 0:
                del self._recent_set[old]
        self._recent.append(key)
        self._recent_set[key] += 1

    def is_echo(self, msg: can.Message) -> bool:
        """Our own frame coming back (udp_multicast echoes what a node sends)."""
        return (msg.arbitration_id, bytes(msg.data)) in self._recent_set

    def is_own(self, msg: can.Message) -> bool:
        """A frame carrying one of our IDs that we did not send: another node transmits as us."""
        return (not msg.is_extended_id) and msg.arbitration_id in self.own_ids and not self.is_echo(msg)
