"""The compiled codec against cantools, its reference: every frame of the DBC,
fuzzed values across each signal's whole range, byte for byte and value for value."""
import random

import pytest
from cantools.database import EncodeError

from drivers.codec import Codec, FrameError
from drivers.frames import FRAME_TYPES

FAST, REF = Codec(), Codec(compiled=False)


def _random_frame(spec, rng):
    values = []
    for name in spec.fields:
        sig = spec.message.get_signal_by_name(name)
        lo, hi = sig.minimum, sig.maximum
        kind = rng.random()
        if kind < 0.1:
            v = lo
        elif kind < 0.2:
            v = hi
        else:
            v = rng.uniform(lo, hi)
        # integers where the signal is an integer, a value between two LSBs elsewhere
        values.append(round(v) if sig.scale == 1 and sig.offset == 0 else v)
    return FRAME_TYPES[spec.name](*values)


@pytest.mark.parametrize("name", sorted(FAST.specs))
def test_compiled_encoding_is_cantools_byte_for_byte(name):
    rng = random.Random(name)
    spec = FAST.specs[name]
    for k in range(2000):
        frame = _random_frame(spec, rng)
        counter = k % 16
        fast = FAST.encode(name, frame, counter)
        assert fast == REF.encode(name, frame, counter), (frame, counter)
        assert FAST.decode(spec, fast) == REF.decode(REF.specs[name], fast)


@pytest.mark.parametrize("name", sorted(FAST.specs))
def test_compiled_decoding_is_cantools_on_any_bytes(name):
    """Random bytes with a good CRC: the same frame, or the same refusal."""
    from drivers.e2e import frame_crc

    rng = random.Random(name + "bytes")
    spec = FAST.specs[name]
    for _ in range(3000):
        data = bytearray(rng.getrandbits(8) for _ in range(spec.length))
        if spec.protected and data:
            data[0] = frame_crc(spec.frame_id, data)
        outcomes = []
        for codec in (FAST, REF):
            try:
                outcomes.append(codec.decode(codec.specs[name], data))
            except FrameError as exc:
                outcomes.append(exc.kind)
        assert outcomes[0] == outcomes[1], bytes(data).hex()


def test_compiled_encoding_refuses_what_cantools_refuses():
    from drivers.frames import DrivePdoCommand, LoadCell

    for codec in (FAST, REF):
        with pytest.raises(EncodeError, match="target_velocity"):
            codec.encode("DRIVE_X_CMD", DrivePdoCommand(15, 1 << 31))
        codec.encode("DRIVE_X_CMD", DrivePdoCommand(15, (1 << 31) - 1))  # the edge itself goes
        with pytest.raises(EncodeError, match="tension_N"):  # a scaled signal past its range
            codec.encode("LOAD_CELL", LoadCell(1e6, 0))
