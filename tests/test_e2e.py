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
