"""Object lists and trajectories from their header and item frames: accepted only when the header and
every item arrived with matching ListId/TrajId, each index once, within one cycle."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from .codec import Decoded


@dataclass(frozen=True)
class Assembled:
    header: Decoded
    items: tuple[Decoded, ...]         # ordered by index


@dataclass
class Assembler:
    """One multi-frame message: header ``id_key``/``count_key``, items carry ``id_key`` and ``index_key``."""

    id_key: str
    count_key: str
    index_key: str
    header: Decoded | None = None
    items: dict = field(default_factory=dict)
    errors: Counter = field(default_factory=Counter)
    last_stamp: float | None = None

    def on_header(self, h: Decoded) -> None:
        if self.header is not None:
            self.errors["incomplete"] += 1          # the previous one never completed
        stamp = h.signals.get("TimestampMs")
        if stamp is not None and self.last_stamp is not None:
            if (stamp - self.last_stamp) % 2 ** 32 == 0 or (stamp - self.last_stamp) % 2 ** 32 > 2 ** 31:
                self.errors["timestamp_not_advancing"] += 1
                self.header, self.items = None, {}
                return
        self.header, self.items = h, {}

    def on_item(self, it: Decoded) -> Assembled | None:
        h = self.header
        if h is None or it.signals[self.id_key] != h.signals[self.id_key]:
            self.errors["id_mismatch"] += 1
            return None
        idx = int(it.signals[self.index_key])
        n = int(h.signals[self.count_key])
        if idx >= n or idx in self.items:
            self.errors["bad_index"] += 1
            self.header, self.items = None, {}
            return None
        self.items[idx] = it
        if len(self.items) == n:
            return self._complete()
        return None

    def _complete(self) -> Assembled:
        h = self.header
        done = Assembled(h, tuple(self.items[i] for i in range(len(self.items))))
        self.last_stamp = h.signals.get("TimestampMs")
        self.header, self.items = None, {}
        return done

    def empty_list(self) -> Assembled | None:
        """A header announcing zero items is complete by itself."""
        if self.header is not None and int(self.header.signals[self.count_key]) == 0:
            return self._complete()
        return None

    def expire(self, now: float, max_age: float) -> None:
        """Lists must complete within one cycle of their header: drop a partial one that is older."""
        if self.header is not None and now - self.header.arrival >= max_age - 1e-9:
            self.errors["incomplete"] += 1
            self.header, self.items = None, {}
