"""Table-driven encode/decode round trips for every frame of the DBC."""
import math

import cantools
import pytest

from drivers.codec import Packer
from drivers.frames import (
    CW_ENABLE_OPERATION,
    Accelerometer,
    CableAngle,
    DrivePdoCommand,
    DrivePdoStatus,
    DrivePdoVelocity,
    Emcy,
    FirmwareStatus,
    Heartbeat,
    LoadCell,
    LoopStats,
    Nmt,
    Pendant,
    Sdo,
    Sync,
    WinchSensor,
)

DEG = math.pi / 180

CASES = [
    ("SYNC", Sync()),
    ("NMT", Nmt(1, 0)),
    ("NMT", Nmt(130, 3)),
    ("DRIVE_X_CMD", DrivePdoCommand(int(CW_ENABLE_OPERATION), 25_000)),
    ("DRIVE_X_CMD", DrivePdoCommand(0, -(1 << 31))),
    ("DRIVE_Y_CMD", DrivePdoCommand(0xFFFF, (1 << 31) - 1)),
    ("DRIVE_Z_CMD", DrivePdoCommand(0x80, -1)),
    ("CABLE_ANGLE", CableAngle(12 * 0.09 * DEG, -3 * 0.09 * DEG, 0.01, -0.02)),
    ("CABLE_ANGLE", CableAngle(-math.pi, math.pi, -0.8, 0.799609375)),
    ("WINCH_SENSOR", WinchSensor(0.0, 1.25)),
    ("WINCH_SENSOR", WinchSensor(-10.0, 4.095)),
    ("LOAD_CELL", LoadCell(441.45, 0)),
    ("LOAD_CELL", LoadCell(-100.0, 1)),
    ("LOAD_CELL", LoadCell(980.0, 0)),
    ("ACCELEROMETER", Accelerometer(0.0, 0.12, -9.81)),
    ("ACCELEROMETER", Accelerometer(-32.768, 32.764, 0.004)),
    ("DRIVE_X_STATUS", DrivePdoStatus(0x0237, 165_000)),
    ("DRIVE_Y_STATUS", DrivePdoStatus(0x08, -(1 << 31))),
    ("DRIVE_Z_STATUS", DrivePdoStatus(0xFFFF, (1 << 31) - 1)),
    *((f"DRIVE_{a}_TPDO2", DrivePdoVelocity(v)) for a, v in (("X", 60_000), ("Y", -(1 << 31)), ("Z", 0))),
    *((f"DRIVE_{a}_EMCY", Emcy(c, r, d)) for a, c, r, d in (("X", 0x8611, 0x21, 0), ("Y", 0, 0, (1 << 40) - 1),
                                                              ("Z", 0xFFFF, 0xFF, 1))),
    *((f"DRIVE_{a}_SDO_{d}", Sdo(0x40, 0x6041, 0, 0)) for a in "XYZ" for d in ("RX", "TX")),
    ("DRIVE_X_SDO_TX", Sdo(0x80, 0x6060, 0, 0x06090030)),
    *((f"HB_{n}", Heartbeat(s)) for n, s in (("FIRMWARE", 5), ("DRIVE_X", 0), ("DRIVE_Y", 127), ("DRIVE_Z", 4),
                                               ("ANGLE_SENSOR", 5), ("WINCH_SENSOR", 5), ("LOAD_CELL", 5),
                                               ("ACCELEROMETER", 5), ("PENDANT", 5))),
    ("PENDANT", Pendant(1, 2, 0, 0, 0, 1.65, 1.075)),
    ("PENDANT", Pendant(0, 3, 1, 1, 1, 0.0, 6.5535)),
    ("FW_STATUS", FirmwareStatus(2, 1, 0, 0, 1, (1 << 20) - 1, 45.0, 1.25)),
    ("FW_STATUS", FirmwareStatus(5, 0, 1, 1, 0, 0, 0.0, 5.1)),
    ("FW_LOOP_STATS", LoopStats(17, 120, 640, 0, 0)),
    ("FW_LOOP_STATS", LoopStats(4095, 4095, 4095, 4095, 65535)),
]


def test_the_table_covers_every_frame(codec):
    assert {name for name, _ in CASES} == set(codec.specs)


@pytest.mark.parametrize("name,frame", CASES, ids=[f"{n}-{i}" for i, (n, _) in enumerate(CASES)])
def test_round_trip(codec, name, frame):
    spec = codec.specs[name]
    msg = Packer(codec).pack(name, frame)
    assert msg.arbitration_id == spec.frame_id and len(msg.data) == spec.length
    decoded, counter = codec.decode(spec, msg.data)
    assert type(decoded) is type(frame)
    for field in spec.fields:
        lsb = spec.message.get_signal_by_name(field).scale
        assert getattr(decoded, field) == pytest.approx(getattr(frame, field), abs=lsb / 2 + 1e-12), field
    assert counter == (0 if spec.protected else None)


def test_counter_advances_and_crc_is_filled(codec):
    packer = Packer(codec)
    frame = Accelerometer(0.0, 0.0, -9.81)
    spec = codec.specs["ACCELEROMETER"]
    counters = [codec.decode(spec, packer.pack("ACCELEROMETER", frame).data)[1] for _ in range(20)]
    assert counters == [i % 16 for i in range(20)]


def test_encoding_out_of_range_refuses(codec):
    # cantools' strict encoding names the signal and its limit; nothing goes on the wire
    with pytest.raises(cantools.database.EncodeError, match="target_velocity.*2147483647"):
        codec.encode("DRIVE_X_CMD", DrivePdoCommand(15, 1 << 31))
