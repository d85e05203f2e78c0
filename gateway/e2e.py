"""AUTOSAR E2E profile 2 CRC (CRC-8H2F over bytes 1.. of the payload and the DataID), table-driven, for
every frame the codec sends or receives (codec.py).

cantools' ``compute_profile2_crc`` runs crccheck's bit-by-bit loop: about 23 us for a 64-byte CAN FD frame,
2.3 ms for one verified trajectory of 100 points. The table has the same polynomial, initial value and
output XOR (taken from crccheck's ``Crc8Autosar``) and is checked against cantools' helper in the tests.
"""

from __future__ import annotations

from crccheck.crc import Crc8Autosar

_POLY = Crc8Autosar._poly             # 0x2F
_INIT = Crc8Autosar._initvalue        # 0xFF
_XOR_OUT = Crc8Autosar._xor_output    # 0xFF


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return tuple(out)


_TABLE = _table()
assert not Crc8Autosar._reflect_input and not Crc8Autosar._reflect_output


def profile2_crc(payload: bytes, data_id: int) -> int:
    """CRC byte of a profile-2 protected payload (byte 0 is the CRC itself and is not covered)."""
    t = _TABLE
    crc = _INIT
    for b in memoryview(payload)[1:]:
        crc = t[crc ^ b]
    return t[crc ^ (data_id & 0xFF)] ^ _XOR_OUT
