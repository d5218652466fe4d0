"""Decoder fuzzing: random frames never raise, and every one is accounted for."""
import random

import can

from drivers.e2e import frame_crc
from drivers.receiver import Receiver

N_FRAMES = 30_000  # 36 frames, 22 of them without E2E: enough of each rejection


def _random_frames(codec, rng):
    ids = list(codec.by_id)
    for _ in range(N_FRAMES):
        kind = rng.random()
        if kind < 0.3:
            frame_id = rng.randrange(0x800)  # any identifier
        else:
            frame_id = rng.choice(ids)
        spec = codec.by_id.get(frame_id)
        if spec is not None and kind < 0.8:
            length = spec.length  # right length, random contents
        else:
            length = rng.randrange(9)
        data = bytearray(rng.randbytes(length))
        if spec is not None and spec.protected and length == spec.length and length and rng.random() < 0.5:
            data[0] = frame_crc(frame_id, data)  # valid CRC over random contents
        yield can.Message(arbitration_id=frame_id, data=data, is_extended_id=rng.random() < 0.02,
                          is_remote_frame=rng.random() < 0.01, check=False)


def test_random_frames_never_raise_and_are_all_counted(codec):
    rng = random.Random(20261214)
    rx = Receiver(codec, {name: 5 for name in codec.specs if name != "SYNC"})
    fed = used = 0
    for i, msg in enumerate(_random_frames(codec, rng)):
        name = rx.feed(msg)
        fed += 1
        used += name is not None
        if i % 7 == 0:
            rx.tick()
    per_source = sum(m.health.frames_seen() for m in rx.monitors.values())
    c = rx.counters
    assert fed == N_FRAMES
    assert per_source + c.unknown_ids + c.not_monitored + c.not_data == fed
    assert used == sum(m.health.frames_ok for m in rx.monitors.values())
    bad = sum(m.health.frames_seen() - m.health.frames_ok for m in rx.monitors.values())
    # the mix was built so that every kind of rejection happens many times
    for kind in ("length_errors", "crc_errors", "range_errors", "repeats"):
        assert sum(getattr(m.health, kind) for m in rx.monitors.values()) > 20, kind
    assert c.unknown_ids > 1000 and c.not_data > 100
    assert bad > N_FRAMES // 5


def test_data_of_a_bad_frame_is_never_used(codec):
    rng = random.Random(7)
    rx = Receiver(codec, {"CABLE_ANGLE": 5})
    spec = codec.specs["CABLE_ANGLE"]
    for _ in range(5000):
        before = rx["CABLE_ANGLE"].latest
        ok_before = rx["CABLE_ANGLE"].health.frames_ok
        data = bytearray(rng.randbytes(spec.length))
        if rng.random() < 0.5:
            data[0] = frame_crc(spec.frame_id, data)
        name = rx.feed(can.Message(arbitration_id=spec.frame_id, data=data, is_extended_id=False))
        if name is None:
            assert rx["CABLE_ANGLE"].latest is before
            assert rx["CABLE_ANGLE"].health.frames_ok == ok_before
        else:
            assert rx["CABLE_ANGLE"].latest is not before
