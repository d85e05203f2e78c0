"""CAN codec: cantools encode/decode of gateway/fsgw.dbc plus AUTOSAR E2E profile 2 (CRC byte 0, counter
byte 1 low nibble, one DataID per message from the DBC attribute ``DataID``) and, with a ``SecOC``, the
authentication trailer of ``secoc.py``. Every frame's CRC, sent or received, is the table-driven one of
``e2e.py`` (tested equal to cantools' profile-2 helper on any payload and DataID, and 15x faster: the
helper's bit-by-bit loop took about half of a received frame's decode)."""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Mapping

import can
import cantools

from .e2e import profile2_crc
from .secoc import SYNC_MESSAGE, TRAILER_BYTES, Node, SecOC

TRAILER_SIGNALS = ("SecOCFreshness", "SecOCMAC")

DBC_RESOURCE = "fsgw.dbc"       # package data of ``gateway`` (read with importlib.resources: also from a wheel)


def product_dbc() -> str:
    """The text of the product's DBC, the CAN contract."""
    return resources.files("gateway").joinpath(DBC_RESOURCE).read_text(encoding="utf-8")


class Check(enum.Enum):
    """The receive check a frame failed; its value is the counter it is reported under."""

    ERROR_FRAME = "error_frame"
    UNKNOWN_ID = "unknown_id"
    FORMAT = "format"
    DLC = "dlc"
    CRC = "crc"
    RANGE = "range"
    AUTH = "auth"           # SecOC: MAC or freshness


class DecodeError(Exception):
    """A frame that fails a check (``kind``)."""

    def __init__(self, kind: Check, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Decoded:
    name: str
    frame_id: int
    counter: int
    signals: Mapping[str, float]
    arrival: float                 # gateway monotonic clock [s]


class Codec:
    """Encode and check frames of one DBC. Decoding is strict: every check failing raises DecodeError."""

    def __init__(self, dbc_path: str | Path | None = None, secoc: SecOC | None = None) -> None:
        self.db = (cantools.database.load_string(product_dbc(), database_format="dbc", strict=True)
                   if dbc_path is None else cantools.database.load_file(str(dbc_path), strict=True))
        self.by_id = {m.frame_id: m for m in self.db.messages}
        self.by_name = {m.name: m for m in self.db.messages}
        self.data_id = {}
        for m in self.db.messages:
            attr = m.dbc.attributes.get("DataID") if m.dbc else None
            if attr is None:
                raise ValueError(f"{dbc_path or DBC_RESOURCE}: message {m.name} has no DataID attribute")
            self.data_id[m.name] = int(attr.value)
        self.limits = {m.name: {s.name: (s.minimum, s.maximum) for s in m.signals} for m in self.db.messages}
        self._ranged = {name: {k: v for k, v in lim.items() if k not in TRAILER_SIGNALS}   # the trailer is
                        for name, lim in self.limits.items()}                           # all of its range
        self.sender = {m.name: Node[m.senders[0]] for m in self.db.messages if m.name != SYNC_MESSAGE}
        for m in self.db.messages:
            mac = m.get_signal_by_name("SecOCMAC") if "SecOCMAC" in self.limits[m.name] else None
            if mac is None or mac.start != 8 * (m.length - TRAILER_BYTES) + 8:
                raise ValueError(f"{dbc_path or DBC_RESOURCE}: message {m.name} has no SecOC trailer at its end")
        self.secoc = secoc

    def encode_sync(self, node: Node, counter: int) -> can.Message:
        """``node``'s FreshnessSync (needs a SecOC that signs as ``node``)."""
        value = self.secoc.sync_value(node)
        return self.encode(SYNC_MESSAGE, {"Node": node.value, "SyncFreshness": value}, counter, node=node, fv=value)

    def encode(self, name: str, signals: Mapping[str, float], counter: int, node: Node | None = None,
               fv: int | None = None) -> can.Message:
        """A CAN FD frame with counter, SecOC trailer (with a SecOC) and CRC. Values are range-checked
        (ValueError if out of range)."""
        m = self.by_name[name]
        data = {s.name: 0 for s in m.signals}
        data.update(signals)
        data["Counter"] = counter & 0xF
        data["CRC"] = 0
        limits = self.limits[name]
        for key, value in data.items():
            if key not in limits:
                raise ValueError(f"{name}: no signal {key}")
            kind = type(value)
            if kind is not int and (kind is not float or not math.isfinite(value)):   # the usual two: fast
                value = data[key] = _plain(name, key, value)
            lo, hi = limits[key]
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                raise ValueError(f"{name}.{key} = {value} outside [{lo}, {hi}]")
        try:
            # the range check above is cantools' strict check (and 2.5x cheaper than strict=True)
            payload = bytearray(m.encode(data, strict=False, scaling=True, padding=True))
        except (cantools.database.EncodeError, OverflowError, KeyError, TypeError) as exc:
            raise ValueError(f"{name}: {exc}") from exc
        return self.seal(name, payload, node, fv)

    def seal(self, name: str, payload: bytearray, node: Node | None = None, fv: int | None = None) -> can.Message:
        """The frame of an encoded payload: its SecOC trailer (if this codec signs as the sender; a node
        without the key sends a zero trailer) and its CRC. ``fv``: the freshness value to sign with (default:
        the sender's next)."""
        node = node or self.sender.get(name)
        if self.secoc is not None and node in self.secoc.tx_nodes:
            self.secoc.sign(node, self.data_id[name], payload, fv)
        payload[0] = profile2_crc(payload, self.data_id[name])
        return can.Message(arbitration_id=self.by_name[name].frame_id, data=bytes(payload), is_extended_id=False,
                           is_fd=True, bitrate_switch=True)

    def decode(self, msg: can.Message, arrival: float) -> Decoded:
        """Checks ID, frame format, length, CRC, finiteness and DBC ranges; raises DecodeError."""
        if msg.is_error_frame:
            raise DecodeError(Check.ERROR_FRAME, "error frame")
        m = self.by_id.get(msg.arbitration_id)
        if m is None or msg.is_extended_id:
            raise DecodeError(Check.UNKNOWN_ID, f"unknown frame id 0x{msg.arbitration_id:x}")
        if msg.is_remote_frame:
            raise DecodeError(Check.FORMAT, f"{m.name}: remote frame")
        payload = bytes(msg.data)
        if len(payload) != m.length:
            raise DecodeError(Check.DLC, f"{m.name}: length {len(payload)}, expected {m.length}")
        crc = profile2_crc(payload, self.data_id[m.name])
        if crc != payload[0]:
            raise DecodeError(Check.CRC, f"{m.name}: CRC mismatch (got 0x{payload[0]:02x}, expected 0x{crc:02x})")
        self._authenticate(m.name, payload)
        try:
            sig = m.decode(payload, decode_choices=False, scaling=True)
        except Exception as exc:  # noqa: BLE001 - cantools raises several kinds; all mean "bad frame"
            raise DecodeError(Check.FORMAT, f"{m.name}: cannot decode ({exc})") from exc
        for key, (lo, hi) in self._ranged[m.name].items():
            value = float(sig[key])
            if not math.isfinite(value):
                raise DecodeError(Check.RANGE, f"{m.name}.{key}: not finite")
            if (lo is not None and value < lo - 1e-9) or (hi is not None and value > hi + 1e-9):
                raise DecodeError(Check.RANGE, f"{m.name}.{key} = {value} outside [{lo}, {hi}]")
        return Decoded(m.name, m.frame_id, int(sig["Counter"]), {k: float(v) for k, v in sig.items()}, arrival)

    def _authenticate(self, name: str, payload: bytes) -> None:
        """The SecOC check of a frame whose sender this codec verifies (after the CRC: a frame damaged on the
        wire is an E2E error, not an attack)."""
        if self.secoc is None:
            return
        if name == SYNC_MESSAGE:
            why = self.secoc.verify_sync(self.data_id[name], payload)
        elif self.sender[name] in self.secoc.rx_nodes:
            why = self.secoc.verify(self.sender[name], self.data_id[name], payload)
        else:
            return
        if why is not None:
            raise DecodeError(Check.AUTH, f"{name}: {why.value}")


def _plain(name: str, key: str, value) -> int | float:
    """A finite real number as a plain Python one: cantools takes any other type (numpy's too) for a choice
    name. ValueError otherwise."""
    if not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}.{key}: not a finite number ({value!r})")
    return int(value) if isinstance(value, numbers.Integral) else float(value)


def receive_filters(codec: Codec) -> list[dict]:
    """python-can ``can_filters`` that pass exactly the DBC's standard IDs."""
    return [{"can_id": m.frame_id, "can_mask": 0x7FF, "extended": False} for m in codec.db.messages]
