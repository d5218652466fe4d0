"""Table-driven encode/decode round trips for every frame of the DBC."""
import math

import cantools
import pytest

from drivers.codec import Packer
from drivers.frames import (
    CW_ENABLE_OPERATION,
    Accelerometer,
    CableAngle,
    DriveCommand,
    DriveStatus,
    FirmwareStatus,
    LoadCell,
    LoopStats,
    Pendant,
    Sync,
    WinchSensor,
)

DEG = math.pi / 180

CASES = [
    ("SYNC", Sync()),
    ("DRIVE_X_CMD", DriveCommand(int(CW_ENABLE_OPERATION), 0.25)),
    ("DRIVE_X_CMD", DriveCommand(0, -1.6384)),
    ("DRIVE_Y_CMD", DriveCommand(0x1F, 1.6383)),
    ("DRIVE_Z_CMD", DriveCommand(2, -0.0001)),
    ("CABLE_ANGLE", CableAngle(12 * 0.09 * DEG, -3 * 0.09 * DEG, 0.01, -0.02)),
    ("CABLE_ANGLE", CableAngle(-math.pi, math.pi, -0.8, 0.799609375)),
    ("WINCH_SENSOR", WinchSensor(0.0, 1.25)),
    ("WINCH_SENSOR", WinchSensor(-10.0, 4.095)),
    ("LOAD_CELL", LoadCell(441.45, 0)),
    ("LOAD_CELL", LoadCell(-100.0, 1)),
    ("LOAD_CELL", LoadCell(980.0, 0)),
    ("ACCELEROMETER", Accelerometer(0.0, 0.12, -9.81)),
    ("ACCELEROMETER", Accelerometer(-32.768, 32.764, 0.004)),
    ("DRIVE_X_STATUS", DriveStatus(0x37, 1.65, 0.6)),
    ("DRIVE_Y_STATUS", DriveStatus(0x08, 0.0, -3.2768)),
    ("DRIVE_Z_STATUS", DriveStatus(0xFF, 5.24287, 3.2767)),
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
    with pytest.raises(cantools.database.EncodeError, match="target_velocity_mps.*1.6383"):
        codec.encode("DRIVE_X_CMD", DriveCommand(15, 2.0))
