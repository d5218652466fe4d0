"""E2E fault detection: dropped, repeated, corrupted and stale frames."""
import can
import pytest

from drivers.codec import Codec, Packer
from drivers.e2e import frame_crc
from drivers.frames import Accelerometer, CableAngle, LoadCell
from drivers.receiver import Receiver

TIMEOUT = 3
LOAD_CELL_ID = Codec().specs["LOAD_CELL"].frame_id


@pytest.fixture
def rx(codec):
    return Receiver(codec, {"LOAD_CELL": TIMEOUT, "CABLE_ANGLE": TIMEOUT})


@pytest.fixture
def packer(codec):
    return Packer(codec)


def load(n):
    return LoadCell(100.0 + n, 0)


def test_good_frames_update_data_and_validity(rx, packer):
    assert not rx["LOAD_CELL"].valid and rx.latest("LOAD_CELL") is None
    assert rx.feed(packer.pack("LOAD_CELL", load(1))) == "LOAD_CELL"
    assert rx["LOAD_CELL"].valid
    assert rx.latest("LOAD_CELL").tension_N == pytest.approx(101.0, abs=0.015)
    assert rx["LOAD_CELL"].health.errors() == 0


def test_dropped_frames_are_detected_from_the_counter(rx, packer):
    rx.feed(packer.pack("LOAD_CELL", load(0)))
    packer.pack("LOAD_CELL", load(1))  # lost on the way
    packer.pack("LOAD_CELL", load(2))  # lost on the way
    assert rx.feed(packer.pack("LOAD_CELL", load(3))) == "LOAD_CELL"
    h = rx["LOAD_CELL"].health
    assert (h.counter_jumps, h.lost_frames, h.frames_ok) == (1, 2, 2)
    assert rx["LOAD_CELL"].error_this_cycle
    assert rx.latest("LOAD_CELL").tension_N == pytest.approx(103.0, abs=0.015)


def test_repeated_frame_is_counted_and_not_used(rx, packer, codec):
    msg = packer.pack("LOAD_CELL", load(0))
    rx.feed(msg)
    again = can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False)
    assert rx.feed(again) is None
    assert rx["LOAD_CELL"].health.repeats == 1
    # a frame with a stale counter but other contents is a repeat too, and not used
    data = bytearray(codec.encode("LOAD_CELL", load(50), counter=0))
    assert rx.feed(can.Message(arbitration_id=LOAD_CELL_ID, data=data, is_extended_id=False)) is None
    assert rx["LOAD_CELL"].health.repeats == 2
    assert rx.latest("LOAD_CELL").tension_N == pytest.approx(100.0, abs=0.015)


@pytest.mark.parametrize("byte", range(4))
def test_corrupted_frame_is_counted_and_not_used(rx, packer, byte):
    rx.feed(packer.pack("LOAD_CELL", load(0)))
    msg = packer.pack("LOAD_CELL", load(7))
    data = bytearray(msg.data)
    data[byte] ^= 0x10
    assert rx.feed(can.Message(arbitration_id=msg.arbitration_id, data=data,
                               is_extended_id=False)) is None
    assert rx["LOAD_CELL"].health.crc_errors == 1
    assert rx.latest("LOAD_CELL").tension_N == pytest.approx(100.0, abs=0.015)


def test_stale_source_goes_invalid_after_its_timeout_in_cycles(rx, packer):
    rx.feed(packer.pack("LOAD_CELL", load(0)))
    # the tick that ends the frame's own cycle, then TIMEOUT cycles without one
    # are tolerated; the next one makes the source stale
    for cycle in range(TIMEOUT + 2):
        rx.tick()
        assert rx["LOAD_CELL"].valid == (cycle <= TIMEOUT), cycle
        assert rx["LOAD_CELL"].age_cycles == cycle
    assert rx["LOAD_CELL"].health.timeouts == 1
    assert rx.latest("LOAD_CELL") is None
    for _ in range(10):
        rx.tick()
    assert rx["LOAD_CELL"].health.timeouts == 1  # counted once per loss
    rx.feed(packer.pack("LOAD_CELL", load(1)))
    assert rx["LOAD_CELL"].valid


def test_frame_every_cycle_stays_valid(rx, packer):
    for n in range(50):
        rx.feed(packer.pack("LOAD_CELL", load(n)))
        rx.tick()
        assert rx["LOAD_CELL"].valid
    assert rx["LOAD_CELL"].health.errors() == 0


def test_wrong_length_is_counted(rx, packer):
    msg = packer.pack("LOAD_CELL", load(0))
    assert rx.feed(can.Message(arbitration_id=LOAD_CELL_ID, data=msg.data + b"\0",
                               is_extended_id=False)) is None
    assert rx.feed(can.Message(arbitration_id=LOAD_CELL_ID, data=msg.data[:3],
                               is_extended_id=False)) is None
    assert rx["LOAD_CELL"].health.length_errors == 2


def test_value_out_of_range_is_counted_even_with_a_good_crc(rx, codec):
    spec = codec.specs["CABLE_ANGLE"]
    # 14-bit encoder count of 4000 (one revolution) is beyond the mechanism's travel
    raw = spec.message.encode({"crc": 0, "counter": 0, "theta1_enc_rad": 0, "theta2_enc_rad": 0,
                               "theta1_hall_rad": 0, "theta2_hall_rad": 0}, strict=False)
    values = spec.message.decode(raw, decode_choices=False)
    values["theta1_enc_rad"] = 4000 * spec.message.get_signal_by_name("theta1_enc_rad").scale
    data = bytearray(spec.message.encode(values, strict=False))
    data[0] = frame_crc(spec.frame_id, data)
    assert rx.feed(can.Message(arbitration_id=spec.frame_id, data=data, is_extended_id=False)) is None
    assert rx["CABLE_ANGLE"].health.range_errors == 1
    assert rx.latest("CABLE_ANGLE") is None


def test_unknown_and_unmonitored_identifiers_are_ignored_and_counted(rx, packer):
    rx.feed(can.Message(arbitration_id=0x7AB, data=b"\x01", is_extended_id=False))
    rx.feed(can.Message(arbitration_id=LOAD_CELL_ID, data=b"\x01", is_extended_id=True))
    rx.feed(packer.pack("ACCELEROMETER", Accelerometer(0, 0, -9.8)))
    assert rx.counters.unknown_ids == 1
    assert rx.counters.unknown_id_set == {0x7AB}
    assert rx.counters.not_data == 1
    assert rx.counters.not_monitored == 1


def test_the_two_sources_are_independent(rx, packer):
    rx.feed(packer.pack("CABLE_ANGLE", CableAngle(0.0, 0.0, 0.0, 0.0)))
    rx.feed(can.Message(arbitration_id=LOAD_CELL_ID, data=b"\0\0\0\0", is_extended_id=False))
    assert rx["CABLE_ANGLE"].health.errors() == 0
    assert rx["LOAD_CELL"].health.crc_errors == 1


# --- the counter window (AUTOSAR E2E P1 MaxDeltaCounter) and foreign senders ------------

MAX_STEP, RESYNC = 3, 2


@pytest.fixture
def e2e_rx(codec):
    return Receiver(codec, {"LOAD_CELL": 100}, max_counter_step=MAX_STEP, resync_frames=RESYNC,
                    own_ids=frozenset({codec.specs["DRIVE_X_CMD"].frame_id}))


def _frames(packer, n):
    return [packer.pack("LOAD_CELL", load(k)) for k in range(n)]


@pytest.mark.parametrize("lost", range(0, 15))
def test_a_step_up_to_the_window_is_taken_one_beyond_is_a_wrong_sequence(e2e_rx, packer, lost):
    """Frames lost up to MaxDeltaCounter - 1 are only counted; one more and the frame
    is dropped and the source resynchronises (RESYNC frames in order before data)."""
    frames = _frames(packer, 2 + lost + RESYNC + 1)
    m = e2e_rx["LOAD_CELL"]
    assert e2e_rx.feed(frames[0]) == "LOAD_CELL"
    taken = e2e_rx.feed(frames[1 + lost])
    step = lost + 1
    if step <= MAX_STEP:
        assert taken == "LOAD_CELL" and m.latest.tension_N == pytest.approx(load(1 + lost).tension_N, abs=0.03)
        assert m.health.lost_frames == lost and m.health.wrong_sequence == 0
    else:
        assert taken is None and m.latest.tension_N == pytest.approx(100.0, abs=0.03), \
            "a wrong sequence never replaces the data"
        assert m.health.wrong_sequence == 1 and m.error_this_cycle
        for k in range(RESYNC):  # in order again, not yet trusted
            assert e2e_rx.feed(frames[2 + lost + k]) is None
        assert e2e_rx.feed(frames[2 + lost + RESYNC]) == "LOAD_CELL"
        assert m.health.resync_frames == RESYNC


@pytest.mark.parametrize("age", range(0, 16 - MAX_STEP))
def test_an_old_frame_never_replaces_newer_data(e2e_rx, packer, age):
    """A frame ``age`` periods older than the newest arriving after it (a counter
    step of 16 - age, or a repeat): dropped, and the newer data stays. (Older than
    16 - MaxDeltaCounter the 4-bit counter has wrapped: such a frame looks new; the
    README says so.)"""
    frames = _frames(packer, 20)
    for f in frames[:16]:
        e2e_rx.feed(f)
    newest = e2e_rx["LOAD_CELL"].latest
    assert e2e_rx.feed(frames[15 - age]) is None
    assert e2e_rx["LOAD_CELL"].latest == newest


@pytest.mark.parametrize("age", range(16 - MAX_STEP, 16))
def test_a_frame_old_enough_for_the_counter_to_wrap_looks_new(e2e_rx, packer, age):
    """The limit of a 4-bit counter, pinned so nobody believes it does more."""
    frames = _frames(packer, 20)
    for f in frames[:16]:
        e2e_rx.feed(f)
    assert e2e_rx.feed(frames[15 - age]) == "LOAD_CELL"


def test_without_a_window_every_step_is_taken(codec, packer):
    """The drivers' default (no window) is the old behaviour, for tools that only count."""
    rx = Receiver(codec, {"LOAD_CELL": 100})
    frames = _frames(packer, 12)
    rx.feed(frames[0])
    assert rx.feed(frames[11]) == "LOAD_CELL" and rx["LOAD_CELL"].health.lost_frames == 10


def test_own_identifiers_from_another_node_are_reported(e2e_rx, codec):
    from drivers.frames import DrivePdoCommand
    msg = Packer(codec).pack("DRIVE_X_CMD", DrivePdoCommand(15, 80_000))
    assert e2e_rx.feed(msg) is None
    assert e2e_rx.foreign_this_cycle == 1 and e2e_rx.counters.foreign_own == 1
    assert e2e_rx.counters.foreign_own_ids == {codec.specs["DRIVE_X_CMD"].frame_id}
    e2e_rx.tick()
    assert e2e_rx.foreign_this_cycle == 0 and e2e_rx.counters.foreign_own == 1
