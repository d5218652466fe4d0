import pytest

from drivers.e2e import counter_delta, crc8_j1850, frame_crc


def test_crc8_j1850_check_value():
    # the catalogue check value of CRC-8/SAE-J1850
    assert crc8_j1850(b"123456789") == 0x4B


def test_frame_crc_covers_identifier_and_data_but_not_its_own_byte():
    data = bytes([0x00, 0x12, 0x34, 0x56])
    crc = frame_crc(0x180, data)
    assert crc == crc8_j1850(bytes([0x80, 0x01, 0x12, 0x34, 0x56]))
    assert frame_crc(0x180, bytes([0xAA]) + data[1:]) == crc
    assert frame_crc(0x181, data) != crc
    assert frame_crc(0x180, data[:3] + b"\x57") != crc


def test_counter_delta_wraps():
    assert counter_delta(14, 15) == 1
    assert counter_delta(15, 0) == 1
    assert counter_delta(3, 3) == 0
    assert counter_delta(15, 2) == 3


def _crc8_bitwise(data: bytes, crc: int = 0xFF) -> int:
    """CRC-8 SAE J1850 bit by bit, without a table (final XOR left to the caller)."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def test_the_table_and_the_identifier_prefix_are_the_bitwise_crc():
    """The lookup table and the per-identifier prefix are built once at import: built
    again here, they are the bit-by-bit CRC (make mutants: the import-time tables
    hide a wrong builder from every other test)."""
    from drivers import e2e

    assert e2e._make_table() == tuple(_crc8_bitwise(bytes([b]), 0) for b in range(256))
    for ident in (0, 1, 0x80, 0x180, 0x2FF, 0x7FF, 0x800, 0x1FFF):
        assert e2e._id_prefix(ident) == _crc8_bitwise(bytes([ident & 0xFF, (ident >> 8) & 0xFF]))
    assert frame_crc(0x900, b"\x00\x01") == _crc8_bitwise(bytes([0x00, 0x09, 0x01])) ^ 0xFF


@pytest.mark.parametrize("arbitration_id", [0, 1, 0x7FE, 0x7FF, 0x800, 0x801, 0xFFFF])
def test_frame_crc_is_the_plain_crc_of_the_identifier_bytes_and_the_data_for_any_identifier(arbitration_id):
    """The precomputed prefixes cover the 11-bit identifiers; one beyond them (a
    caller's extended or forged identifier) is computed, not looked up past the table."""
    data = bytes([0x00, 0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE])
    plain = crc8_j1850(bytes([arbitration_id & 0xFF, (arbitration_id >> 8) & 0xFF]) + data[1:])
    assert frame_crc(arbitration_id, data) == plain
