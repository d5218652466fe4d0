"""Benchmark: encode and decode one whole cycle's frames (make bench-codec).

One cycle is what crosses the bus every 2 ms: the seven sensor and drive
frames the nodes answer a SYNC with, the SYNC and the three drive commands.
Encoding packs them (counter and CRC); decoding runs them through the receive
checks (length, CRC, counter, ranges) into dataclasses. Writes p50/p99 in us.
"""
import argparse
import gc
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import summary_us, write_result  # noqa: E402

from drivers.codec import Codec, Packer
from drivers.frames import (
    CW_ENABLE_OPERATION,
    Accelerometer,
    CableAngle,
    DrivePdoCommand,
    DrivePdoStatus,
    LoadCell,
    Sync,
    WinchSensor,
)
from drivers.receiver import Receiver


def cycle_frames(k: int):
    s = math.sin(k * 0.01)
    return [
        ("SYNC", Sync(k % 240 + 1)),
        ("CABLE_ANGLE", CableAngle(0.02 * s, -0.01 * s, 0.021 * s, -0.011 * s)),
        ("WINCH_SENSOR", WinchSensor(0.1 * s, 1.25 + 0.1 * s)),
        ("LOAD_CELL", LoadCell(441.0 + 5 * s, 0)),
        ("ACCELEROMETER", Accelerometer(0.3 * s, -0.2 * s, -9.81 + 0.1 * s)),
        # the drives' TPDO1 and RPDO1, in counts (10 um)
        ("DRIVE_X_STATUS", DrivePdoStatus(0x237, round((1.6 + 0.2 * s) * 1e5))),
        ("DRIVE_Y_STATUS", DrivePdoStatus(0x237, round((1.0 - 0.2 * s) * 1e5))),
        ("DRIVE_Z_STATUS", DrivePdoStatus(0x237, 125_000)),
        ("DRIVE_X_CMD", DrivePdoCommand(int(CW_ENABLE_OPERATION), round(0.3 * s * 1e5))),
        ("DRIVE_Y_CMD", DrivePdoCommand(int(CW_ENABLE_OPERATION), round(-0.3 * s * 1e5))),
        ("DRIVE_Z_CMD", DrivePdoCommand(int(CW_ENABLE_OPERATION), round(0.05 * s * 1e5))),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cycles", type=int, default=100_000)
    parser.add_argument("--out", default="build/bench/codec.json")
    args = parser.parse_args(argv)
    codec = Codec()
    packer = Packer(codec)
    rx = Receiver(codec, {name: 10 for name, _ in cycle_frames(0)})
    inputs = [cycle_frames(k) for k in range(1000)]
    enc_us, dec_us = [], []
    clock = time.perf_counter_ns
    gc.disable()
    for k in range(args.cycles):
        frames = inputs[k % 1000]
        t0 = clock()
        msgs = [packer.pack(name, frame) for name, frame in frames]
        t1 = clock()
        for msg in msgs:
            rx.feed(msg)
        rx.tick()
        t2 = clock()
        enc_us.append((t1 - t0) / 1000)
        dec_us.append((t2 - t1) / 1000)
        if k % 10_000 == 0:
            gc.collect()
    gc.enable()
    errors = sum(m.health.errors() for m in rx.monitors.values())
    if errors:
        print(f"bench-codec: {errors} receive errors: the benchmark's frames are wrong", file=sys.stderr)
        return 1
    total = [a + b for a, b in zip(enc_us, dec_us)]
    write_result({"cycles": args.cycles, "frames_per_cycle": len(inputs[0]), **summary_us(total),
                  **summary_us(enc_us, "encode_"), **summary_us(dec_us, "decode_")}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
