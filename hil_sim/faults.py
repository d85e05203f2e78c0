"""Fault injection between the simulator and the gateway: a python-can bus wrapper on the gateway's side.

``FaultyBus(bus, clock, faults)`` passes frames through unchanged except while a fault's time window is
active (simulation clock). Faults act on the frames the gateway receives (by message name):
loss, delay, duplication, reordering, CRC corruption, counter jumps, replays of old frames, silence
(a stream stops), out-of-range values (with a valid CRC and counter: only the range check can catch
them), error frames, and the interface going away (``recv`` raises ``OSError``).

Counter jumps and out-of-range values model a faulty sender: such frames are signed again (SecOC, with
the simulation keys and the frame's own freshness value), so the E2E and range checks are what catches
them. The other faults happen on the wire: a duplicated or replayed frame fails its SecOC check.
"""

from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import can
from cantools.autosar import compute_profile2_crc

from gateway.codec import Codec, DecodeError
from gateway.secoc import INPUT_NODES, Keys, SecOC

INPUTS = ("EgoState", "ObjectListHeader", "ObjectData", "IntendedTrajHeader", "IntendedTrajPoint")


@dataclass
class Fault:
    """One fault: ``kind`` on the streams ``messages`` while ``t_on <= t < t_off`` (simulation seconds)."""

    kind: str                       # loss | delay | duplicate | reorder | crc | counter_jump | replay |
    #                                 silence | out_of_range | error_frames | interface_gone
    messages: tuple[str, ...] = INPUTS
    t_on: float = 0.0
    t_off: float = float("inf")
    p: float = 1.0                  # probability per frame (loss) or fraction of frames affected
    delay_s: float = 0.0
    signal: str = ""                # out_of_range: the signal to set
    raw: int = 0                    #   ... to this raw value
    seed: int = 0
    injected: int = field(default=0, init=False)

    def active(self, t: float) -> bool:
        return self.t_on <= t < self.t_off


class FaultyBus(can.BusABC):
    """Wraps the gateway's bus; ``send`` passes through, ``recv`` applies the active faults."""

    def __init__(self, bus: can.BusABC, clock: Callable[[], float], faults: list[Fault],
                 codec: Codec | None = None) -> None:
        self.inner = bus
        self.clock = clock
        self.faults = faults
        # follows the senders' freshness values, to sign a faulty sender's frames as the sender would
        self.codec = codec or Codec(secoc=SecOC(keys=Keys.for_simulation(), tx_nodes=INPUT_NODES,
                                                rx_nodes=INPUT_NODES, fv_start=0))
        self.channel_info = f"faulty({getattr(bus, 'channel_info', '')})"
        self._ids = {name: self.codec.by_name[name].frame_id for name in self.codec.by_name}
        self._names = {v: k for k, v in self._ids.items()}
        self._rng = {id(f): random.Random(f.seed) for f in faults}
        self._ready: deque[can.Message] = deque()
        self._delayed: list[tuple[float, int, can.Message]] = []
        self._held: dict[int, can.Message] = {}
        self._history: dict[int, deque] = {}
        self._seq = 0
        self._error_sent_at = -1.0
        super().__init__(channel=None)

    # python-can plumbing
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()

    def _recv_internal(self, timeout: float | None):
        t = self.clock()
        for f in self.faults:
            if f.kind == "interface_gone" and f.active(t):
                f.injected += 1
                while self.inner.recv(timeout=0.0) is not None:   # frames sent meanwhile are lost
                    pass
                raise OSError(19, "No such device (injected)")
        if self._ready:
            return self._ready.popleft(), False
        for f in self.faults:                        # one burst of error frames per cycle while active
            if f.kind == "error_frames" and f.active(t) and t != self._error_sent_at:
                self._error_sent_at = t
                f.injected += 1
                return can.Message(is_error_frame=True, arbitration_id=0x20000004, data=bytes(8)), False
        due = [d for d in self._delayed if d[0] <= t]
        if due:
            self._delayed = [d for d in self._delayed if d[0] > t]
            for _, _, m in sorted(due, key=lambda d: d[1]):
                self._ready.append(m)
        while True:
            msg = self.inner.recv(timeout=0.0)
            if msg is None:
                break
            self._through(msg, t)
            if self._ready:
                break
        if self._ready:
            return self._ready.popleft(), False
        return None, False

    # the faults
    def _through(self, msg: can.Message, t: float) -> None:
        name = self._names.get(msg.arbitration_id, "")
        try:
            self.codec.decode(msg, t)
        except DecodeError:
            pass
        hist = self._history.setdefault(msg.arbitration_id, deque(maxlen=20))
        out = [msg]
        for f in self.faults:
            if not f.active(t) or name not in f.messages or not out:
                continue
            rng = self._rng[id(f)]
            if f.kind in ("loss", "silence"):
                if f.kind == "silence" or rng.random() < f.p:
                    f.injected += 1
                    out = []
            elif f.kind == "delay" and rng.random() < f.p:
                f.injected += 1
                for m in out:
                    self._seq += 1
                    self._delayed.append((t + f.delay_s, self._seq, m))
                out = []
            elif f.kind == "duplicate" and rng.random() < f.p:
                f.injected += 1
                out = out + [_copy(m) for m in out]
            elif f.kind == "reorder":
                held = self._held.pop(msg.arbitration_id, None)
                if held is None and rng.random() < f.p:
                    f.injected += 1
                    self._held[msg.arbitration_id] = out[-1]
                    out = out[:-1]
                elif held is not None:
                    out = out + [held]                  # the held frame arrives after its successor
            elif f.kind == "crc" and rng.random() < f.p:
                f.injected += 1
                out = [self._patch(m, crc_xor=0x5A) for m in out]
            elif f.kind == "counter_jump" and rng.random() < f.p:
                f.injected += 1
                out = [self._patch(m, counter_add=5) for m in out]
            elif f.kind == "replay" and rng.random() < f.p and len(hist) >= 10:
                f.injected += 1
                out = [_copy(hist[-10])]                 # an old frame, valid CRC, old counter and data
            elif f.kind == "out_of_range" and rng.random() < f.p:
                f.injected += 1
                out = [self._patch(m, signal=(f.signal, f.raw)) for m in out]
        hist.append(msg)
        for held_id, held in list(self._held.items()):   # a held frame is released once its fault ends
            if not any(f.kind == "reorder" and f.active(t) for f in self.faults):
                out.append(held)
                del self._held[held_id]
        self._ready.extend(out)

    def _patch(self, msg: can.Message, crc_xor: int = 0, counter_add: int = 0,
               signal: tuple[str, int] | None = None) -> can.Message:
        """A copy with a changed counter or raw signal value (CRC recomputed) or a corrupted CRC."""
        m = self.codec.by_id.get(msg.arbitration_id)
        data = bytearray(msg.data)
        if m is not None and (counter_add or signal):
            raw = dict(m.decode(bytes(data), decode_choices=False, scaling=False))
            if counter_add:
                raw["Counter"] = (int(raw["Counter"]) + counter_add) & 0xF
            if signal:
                raw[signal[0]] = signal[1]
            data = bytearray(m.encode(raw, scaling=False, strict=False, padding=True))
            node = self.codec.sender.get(m.name)
            sec = self.codec.secoc
            if sec is not None and node in sec.rx_fv:                 # signed again with its own value
                data = bytearray(self.codec.seal(m.name, data, node, fv=sec.rx_fv[node]).data)
            else:
                data[0] = compute_profile2_crc(bytes(data), self.codec.data_id[m.name])
        if crc_xor:
            data[0] ^= crc_xor
        return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=msg.is_extended_id,
                           is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch, timestamp=msg.timestamp)


def _copy(m: can.Message) -> can.Message:
    return can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=m.is_extended_id,
                       is_fd=m.is_fd, bitrate_switch=m.bitrate_switch, timestamp=m.timestamp)
