"""E2E protection in the manner of AUTOSAR profile 1.

CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF) over the
11-bit identifier as two bytes (low byte first) followed by the data bytes
after the CRC byte; a 4-bit alive counter that advances by one per frame.
"""
from __future__ import annotations

_POLY = 0x1D


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table()

COUNTER_MODULO = 16


def crc8_j1850(data: bytes | bytearray, crc: int = 0xFF) -> int:
    """Plain CRC-8 SAE J1850 of ``data`` (check value of b"123456789" is 0x4B)."""
    table = _TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def _id_prefix(arbitration_id: int) -> int:
    crc = _TABLE[0xFF ^ (arbitration_id & 0xFF)]
    return _TABLE[crc ^ ((arbitration_id >> 8) & 0xFF)]


#: the CRC after the two identifier bytes, for every 11-bit identifier
_PREFIX = tuple(_id_prefix(i) for i in range(2048))


def frame_crc(arbitration_id: int, data: bytes | bytearray) -> int:
    """CRC of a protected frame whose byte 0 holds the CRC itself."""
    table = _TABLE
    crc = _PREFIX[arbitration_id] if arbitration_id < 2048 else _id_prefix(arbitration_id)
    for byte in data[1:]:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def counter_delta(previous: int, current: int) -> int:
    """Frames advanced from ``previous`` to ``current``: 0 is a repeat, 1 is in order."""
    return (current - previous) % COUNTER_MODULO
