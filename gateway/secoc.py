"""Authenticated frames in the manner of AUTOSAR SecOC: a truncated AES-128-CMAC over the data ID, the
payload and a freshness value.

Every message ends in a 5-byte trailer: ``SecOCFreshness`` (the freshness value's low byte) and ``SecOCMAC``
(the CMAC's first 4 bytes). The MAC covers the message's DataID (2 bytes, big-endian), the payload's bytes
1 .. end-of-payload before the trailer (the E2E counter and every signal; not the CRC, which covers the
MAC) and the full 64-bit freshness value (big-endian).

Freshness values count per sending node (VEHICLE, PERCEPTION, PLANNER, FSGW): +1 per frame the node sends.
A sender starts from its wall clock in microseconds (so a restarted sender is ahead of everything it sent
before, while its clock is not set back) and sends its full value in a ``FreshnessSync`` frame first and
then every ``SYNC_PERIOD_S``. A receiver takes a sync whose MAC verifies and whose value is ahead of the
last one it accepted from that node; a data frame's full value is the latest accepted value's high bits
with the frame's low byte (the next such value if that is not ahead, or the one after: a receiver may
miss up to 511 of a node's frames, such as the ones it does not consume). So a replayed or duplicated
frame is checked against values it was not signed with and fails, and a receiver that lost more than
that is back at the node's next sync.

Keys: one AES-128 key per node, in a TOML file (``NODE = "32 hex digits"``) that only its owner (the
service's user or root) may read.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import sys
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Mapping

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class Node(Enum):
    """The nodes of the DBC; the values are ``FreshnessSync.Node``'s."""

    VEHICLE = 0
    PERCEPTION = 1
    PLANNER = 2
    FSGW = 3


MAC_BYTES = 4
FV_BYTES = 1
TRAILER_BYTES = FV_BYTES + MAC_BYTES
KEY_BYTES = 16
ACCEPTANCE_WINDOW = 0x200        # a frame's value may be this far ahead of the last accepted one (2 MAC checks)
SYNC_PERIOD_S = 1.0              # a sender's FreshnessSync period
SYNC_MESSAGE = "FreshnessSync"
SYNC_NODE_BYTE = 2               # FreshnessSync: Node at byte 2, the full value (53 bits) from byte 3 on
SYNC_VALUE = slice(3, 11)
SYNC_VALUE_MASK = (1 << 53) - 1  # a float holds it exactly: 285 years of microseconds


class KeyFileError(ValueError):
    """A key file that cannot be used (missing, readable by others, malformed)."""


class AuthFailure(Enum):
    """Why a frame was not authenticated."""

    NO_SYNC = "no freshness value of the sender yet (waiting for its FreshnessSync)"
    MAC = "MAC does not verify (forged, replayed, or more than 511 of the sender's frames lost)"
    STALE_SYNC = "FreshnessSync not ahead of the last accepted value (replayed)"
    UNKNOWN_NODE = "FreshnessSync for a node without a key"


@dataclass(frozen=True)
class Keys:
    """One AES-128 key per node."""

    by_node: Mapping[Node, bytes]

    @staticmethod
    def generate() -> "Keys":
        return Keys(by_node={n: secrets.token_bytes(KEY_BYTES) for n in Node})

    @staticmethod
    def for_simulation() -> "Keys":
        """Fixed keys for simulated vehicles and tests (never for a vehicle: they are public)."""
        return Keys(by_node={n: hashlib.sha256(b"fsgw simulation key " + n.name.encode()).digest()[:KEY_BYTES]
                             for n in Node})

    def to_toml(self) -> str:
        lines = ["# fsgw SecOC keys: one AES-128 key per node (32 hex digits); readable by the service user only"]
        lines += [f'{n.name} = "{k.hex()}"' for n, k in self.by_node.items()]
        return "\n".join(lines) + "\n"


def load_keys(path: str | os.PathLike, check_owner: bool = True) -> Keys:
    """Read a key file; with ``check_owner`` refuse one that group or others could read or write, or that
    belongs to anybody but this process's user or root (the config's permissions check, stricter: keys are
    secrets)."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot read the key file ({exc.strerror})") from exc
    if check_owner:
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"{p}: the key file is not a regular file")
        if st.st_mode & 0o077:
            raise KeyFileError(f"{p}: the key file is accessible to group or others (mode {st.st_mode & 0o777:04o}; "
                            "chmod 600)")
        if st.st_uid not in (os.geteuid(), 0):
            raise KeyFileError(f"{p}: the key file belongs to uid {st.st_uid}, neither this service's user nor root")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise KeyFileError(f"{p}: {exc}") from exc
    return Keys(by_node={n: _key(p, data, n) for n in Node})


def write_keys(path: str | os.PathLike, keys: Keys) -> None:
    """A new key file, created readable and writable by its owner only (never overwrites)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(keys.to_toml())


def _key(p: Path, data: Mapping, node: Node) -> bytes:
    v = data.get(node.name)
    try:
        key = bytes.fromhex(v) if isinstance(v, str) else b""
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{p}: {node.name}: expected a key of {2 * KEY_BYTES} hex digits")
    return key


@dataclass
class SecOC:
    """One node's view: it signs as ``tx_nodes`` and verifies the frames of ``rx_nodes``. Its state is the
    freshness value per node; a frame that fails changes none of it."""

    keys: Keys
    tx_nodes: frozenset[Node]
    rx_nodes: frozenset[Node]
    fv_start: int                                        # the senders' first freshness value
    tx_fv: dict[Node, int] = field(default_factory=dict)
    rx_fv: dict[Node, int] = field(default_factory=dict)
    _cmacs: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for n in self.tx_nodes:
            self.tx_fv.setdefault(n, self.fv_start)
        self._cmacs = {n: CMAC(algorithms.AES(k)) for n, k in self.keys.by_node.items()}

    def mac(self, node: Node, data_id: int, payload: bytes, fv: int) -> bytes:
        """The truncated CMAC of a payload (its trailer excluded) under ``node``'s key."""
        c = self._cmacs[node].copy()                     # a keyed CMAC copied: 5x cheaper than a new one
        c.update(data_id.to_bytes(2, "big") + bytes(payload[1:len(payload) - TRAILER_BYTES]) + fv.to_bytes(8, "big"))
        return c.finalize()[:MAC_BYTES]

    def sign(self, node: Node, data_id: int, payload: bytearray, fv: int | None = None) -> int:
        """Writes the trailer of a frame ``node`` sends, with its next freshness value (or ``fv``, for a
        FreshnessSync); returns the value used."""
        fv = self.tx_fv[node] + 1 if fv is None else fv
        self.tx_fv[node] = fv
        n = len(payload)
        payload[n - TRAILER_BYTES] = fv & 0xFF
        payload[n - MAC_BYTES:] = self.mac(node, data_id, payload, fv)
        return fv

    def sync_value(self, node: Node) -> int:
        """The value a FreshnessSync of ``node`` carries now: the next one it would use."""
        return self.tx_fv[node] + 1

    def verify(self, node: Node, data_id: int, payload: bytes) -> AuthFailure | None:
        """Checks a data frame of ``node``; on success its freshness value is accepted."""
        latest = self.rx_fv.get(node)
        if latest is None:
            return AuthFailure.NO_SYNC
        fv = (latest & ~0xFF) | payload[len(payload) - TRAILER_BYTES]
        if fv <= latest:
            fv += 0x100
        for candidate in range(fv, fv + ACCEPTANCE_WINDOW, 0x100):
            if self._verifies(node, data_id, payload, candidate):
                self.rx_fv[node] = candidate
                return None
        return AuthFailure.MAC

    def verify_sync(self, data_id: int, payload: bytes) -> AuthFailure | None:
        """Checks a FreshnessSync; on success the node's full value is taken from it."""
        try:
            node = Node(payload[SYNC_NODE_BYTE])
        except ValueError:
            return AuthFailure.UNKNOWN_NODE
        if node not in self.rx_nodes:
            return None                                  # a sync this receiver does not need
        fv = int.from_bytes(payload[SYNC_VALUE], "little") & SYNC_VALUE_MASK
        if not self._verifies(node, data_id, payload, fv):
            return AuthFailure.MAC
        latest = self.rx_fv.get(node)
        if latest is not None and fv <= latest:
            return AuthFailure.STALE_SYNC
        self.rx_fv[node] = fv
        return None

    def _verifies(self, node: Node, data_id: int, payload: bytes, fv: int) -> bool:
        return hmac.compare_digest(self.mac(node, data_id, payload, fv), bytes(payload[len(payload) - MAC_BYTES:]))


INPUT_NODES = frozenset({Node.VEHICLE, Node.PERCEPTION, Node.PLANNER})


def gateway_view(keys: Keys, fv_start: int) -> SecOC:
    """The gateway's SecOC: it signs as FSGW and verifies its inputs' senders."""
    return SecOC(keys=keys, tx_nodes=frozenset({Node.FSGW}), rx_nodes=INPUT_NODES, fv_start=fv_start)


def inputs_view(keys: Keys, fv_start: int) -> SecOC:
    """The inputs' senders' SecOC (a simulated vehicle): they sign as themselves and verify the gateway."""
    return SecOC(keys=keys, tx_nodes=INPUT_NODES, rx_nodes=frozenset({Node.FSGW}), fv_start=fv_start)
