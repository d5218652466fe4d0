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


# --- pinned where make mutants found the suite blind (issue 17) ---------------------------

def _bad_crc(msg):
    data = bytearray(msg.data)
    data[0] ^= 0xFF
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False)


@pytest.mark.parametrize("what", ["crc", "repeat", "wrong sequence", "jump"])
def test_every_kind_of_error_is_an_e2e_error_of_its_period_and_only_of_it(codec, packer, what):
    """A bad CRC, a repeat, a wrong sequence and a counter jump each set the source's
    error of the period, which the cycle counts into the E2E bucket (one per source);
    a clean period after the tick counts none. The firmware's own receiver, its window."""
    from firmware.config import Config
    from firmware.inputs import inputs_from_receiver
    from firmware.inputs import receiver as firmware_receiver

    rx = firmware_receiver(codec, Config())
    window = Config().safety.max_counter_step
    frames = _frames(packer, window + 3)
    rx.feed(frames[0])
    rx.tick()
    assert not rx["LOAD_CELL"].error_this_cycle and inputs_from_receiver(rx, 1).e2e_errors == 0
    bad = {"crc": _bad_crc(frames[1]), "repeat": frames[0], "wrong sequence": frames[1 + window],
           "jump": frames[2]}[what]
    rx.feed(bad)
    assert rx["LOAD_CELL"].error_this_cycle is True
    assert inputs_from_receiver(rx, 2).e2e_errors == 1
    rx.tick()
    assert inputs_from_receiver(rx, 3).e2e_errors == 0


def test_counters_count_every_event_not_only_the_first(codec, packer):
    """Two of each: wrong sequences, counter jumps with the frames they lost, late
    frames and timeouts add up (they are the health the bench and the logs report)."""
    rx = Receiver(codec, {"LOAD_CELL": 1}, max_counter_step=MAX_STEP)
    m = rx["LOAD_CELL"]
    f = _frames(packer, 40)
    rx.feed(f[0])
    rx.feed(f[2])   # jump: 1 lost
    rx.feed(f[5])   # jump: 2 lost
    assert (m.health.counter_jumps, m.health.lost_frames) == (2, 3)
    rx.feed(f[10])  # wrong sequence (step 5)
    rx.feed(f[15])  # wrong sequence again
    assert m.health.wrong_sequence == 2
    newest = m.latest
    assert rx.feed(f[16], late=True) is None and rx.feed(f[17], late=True) is None
    assert m.health.late_frames == 2 and m.latest is newest, "a late frame's data is never used"
    for k in (18, 19):
        rx.feed(f[k])
        for _ in range(3):  # timeout 1: stale on the third tick without a frame
            rx.tick()
        assert not m.valid
    assert m.health.timeouts == 2


def test_the_health_partitions_every_frame_and_counts_the_errors(codec, packer):
    """frames_seen is every frame fed (good, late, bad, resynchronising) and errors() the
    bad ones plus the counter jumps, not the late or resynchronising frames."""
    rx = Receiver(codec, {"LOAD_CELL": 100}, max_counter_step=MAX_STEP, resync_frames=RESYNC)
    f = _frames(packer, 16)
    # ok, ok, jump (taken), repeat, bad CRC, ok, wrong sequence, RESYNC in order, ok, late
    fed = [f[0], f[1], f[3], f[3], _bad_crc(f[4]), f[4], f[9], f[10], f[11], f[12]]
    for msg in fed:
        rx.feed(msg)
    rx.feed(f[13], late=True)
    h = rx["LOAD_CELL"].health
    assert (h.frames_ok, h.counter_jumps, h.repeats, h.crc_errors, h.wrong_sequence, h.resync_frames,
            h.late_frames) == (5, 1, 1, 1, 1, RESYNC, 1)
    assert h.frames_seen() == len(fed) + 1
    assert h.errors() == 4  # repeat, CRC, wrong sequence and the jump


def test_a_step_within_the_window_while_resynchronising_restarts_the_count(codec, packer):
    """Resynchronising needs RESYNC frames strictly in order: a step of two (within the
    window) restarts the count; the data is taken only after RESYNC more in order."""
    rx = Receiver(codec, {"LOAD_CELL": 100}, max_counter_step=MAX_STEP, resync_frames=RESYNC)
    m = rx["LOAD_CELL"]
    f = _frames(packer, 20)
    rx.feed(f[0])
    assert rx.feed(f[5]) is None and m.health.wrong_sequence == 1
    assert rx.feed(f[6]) is None            # one in order
    assert rx.feed(f[8]) is None            # a step of two: the count restarts
    assert rx.feed(f[9]) is None            # one in order again
    assert rx.feed(f[10]) is None           # two: resynchronised
    assert rx.feed(f[11]) == "LOAD_CELL"


def test_a_monitor_built_with_its_defaults_takes_every_step_and_resynchronises_at_once(codec, packer):
    """SourceMonitor's defaults: MaxDeltaCounter 15 (every step but a repeat taken), no
    resynchronisation (after a wrong sequence the next frame in order is data), accept()
    takes the data (not late) and keeps its timestamp and arrival time."""
    from drivers.receiver import SourceMonitor

    spec = codec.specs["LOAD_CELL"]
    m = SourceMonitor(spec, 3)
    f = _frames(packer, 20)
    assert m.latest is None and m.max_counter_step == 15
    assert m.accept(codec, f[0].data, 1.5, 2.5) is True
    assert (m.latest_timestamp_s, m.arrival_s) == (1.5, 2.5) and m.silent_cycles == 0
    assert m.accept(codec, f[15].data, 3.0) is True and m.health.lost_frames == 14
    m3 = SourceMonitor(spec, 3, max_counter_step=3)
    m3.accept(codec, f[0].data, None)
    assert m3.accept(codec, f[5].data, None) is False
    assert m3.accept(codec, f[6].data, None) is True, "no resynchronisation by default"


def test_silent_cycles_count_the_ticks_since_any_frame(codec, packer):
    """What the service reads to know whether a node is there: 0 right after a frame
    (good or bad), one more each tick."""
    rx = Receiver(codec, {"LOAD_CELL": 3})
    m = rx["LOAD_CELL"]
    f = _frames(packer, 3)
    rx.feed(f[0])
    assert m.silent_cycles == 0
    for k in range(1, 4):
        rx.tick()
        assert m.silent_cycles == k
    rx.feed(_bad_crc(f[1]))
    assert m.silent_cycles == 0


@pytest.mark.parametrize("timeout,step,ok", [(1, 15, True), (0, 15, False), (3, 1, True), (3, 0, False),
                                             (3, 16, False)])
def test_the_monitor_rejects_a_timeout_below_one_and_a_window_outside_1_to_15(codec, timeout, step, ok):
    from drivers.receiver import SourceMonitor

    spec = codec.specs["LOAD_CELL"]
    if ok:
        assert SourceMonitor(spec, timeout, step).timeout_cycles == timeout
    else:
        with pytest.raises(ValueError, match="LOAD_CELL: (timeout_cycles must be at least 1|max_counter_step must be 1 to 15)"):
            SourceMonitor(spec, timeout, step)


# -- the CANopen network's frames (no alive counter): asynchronous monitors, duplicates ------
def _canopen_rx(codec):
    return Receiver(codec, {"DRIVE_X_STATUS": TIMEOUT, "HB_DRIVE_X": 100, "LOAD_CELL": TIMEOUT},
                    asynchronous=frozenset({"HB_DRIVE_X"}), once_per_cycle=frozenset({"DRIVE_X_STATUS"}))


def test_a_late_heartbeat_is_used_a_late_drive_frame_is_counted_not_used(codec, packer):
    from drivers.frames import DrivePdoStatus, Heartbeat
    rx = _canopen_rx(codec)
    assert rx.feed(packer.pack("HB_DRIVE_X", Heartbeat(5)), late=True) == "HB_DRIVE_X"
    assert rx.latest("HB_DRIVE_X").nmt_state == 5 and rx["HB_DRIVE_X"].health.late_frames == 0
    assert rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 10)), late=True) is None
    assert rx["DRIVE_X_STATUS"].health.late_frames == 1 and rx.latest("DRIVE_X_STATUS") is None


def test_a_second_drive_frame_in_a_period_is_counted_once_each_and_the_newest_used(codec, packer):
    from drivers.frames import DrivePdoStatus
    rx = _canopen_rx(codec)
    assert rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 10))) == "DRIVE_X_STATUS"
    assert rx["DRIVE_X_STATUS"].health.duplicates == 0
    for n, position in enumerate((11, 12), 1):
        assert rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, position))) == "DRIVE_X_STATUS"
        assert rx["DRIVE_X_STATUS"].health.duplicates == n
    assert rx.latest("DRIVE_X_STATUS").position_actual == 12
    # a late one is no duplicate (it is counted as late), nor one of the next period
    rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 13)), late=True)
    rx.tick()
    rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 14)))
    assert rx["DRIVE_X_STATUS"].health.duplicates == 2
    # a source not declared once-per-cycle counts none (its repeats are the alive counter's)
    rx.feed(packer.pack("LOAD_CELL", load(1)))
    rx.feed(packer.pack("LOAD_CELL", load(2)))
    assert rx["LOAD_CELL"].health.duplicates == 0


def test_the_frames_timestamp_is_kept_with_its_data(codec, packer):
    rx = _canopen_rx(codec)
    msg = packer.pack("LOAD_CELL", load(1))
    msg.timestamp = 12.5
    rx.feed(msg, arrival_s=12.6)
    assert rx["LOAD_CELL"].latest_timestamp_s == 12.5 and rx["LOAD_CELL"].arrival_s == 12.6


@pytest.mark.parametrize("kind", ["error", "remote", "extended", "fd"])
def test_frames_that_are_no_data_frames_are_counted_and_never_used(rx, packer, kind):
    msg = packer.pack("LOAD_CELL", load(1))
    setattr(msg, {"error": "is_error_frame", "remote": "is_remote_frame", "extended": "is_extended_id",
                  "fd": "is_fd"}[kind], True)
    assert rx.feed(msg) is None and rx.counters.not_data == 1 and rx.latest("LOAD_CELL") is None


def test_forged_own_frames_are_counted_per_frame_and_per_cycle(codec, packer):
    rx = Receiver(codec, {"LOAD_CELL": TIMEOUT}, own_ids=frozenset({0x201}))
    for _ in range(3):
        rx.feed(can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False))
    assert rx.counters.foreign_own == 3 and rx.foreign_this_cycle == 3
    rx.tick()
    assert rx.foreign_this_cycle == 0 and rx.counters.foreign_own == 3


def test_unknown_identifiers_are_kept_up_to_64(codec, packer):
    rx = Receiver(codec, {"LOAD_CELL": TIMEOUT})
    unknown = [i for i in range(0x100, 0x7FF) if i not in codec.by_id][:70]
    for i in unknown:
        rx.feed(can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False))
    assert rx.counters.unknown_ids == 70 and len(rx.counters.unknown_id_set) == 64


def test_frames_seen_is_the_sum_of_the_nine_partition_counters_and_errors_the_bad_ones():
    """Each counter of the partition given its own power of two: frames_seen is their sum
    exactly (a counter left out or subtracted shows); errors() leaves out the good, late
    and resynchronising frames and adds the counter jumps."""
    from dataclasses import fields

    from drivers.receiver import SourceHealth

    names = [f.name for f in fields(SourceHealth)]
    partition = names[:names.index("resync_frames") + 1]
    assert len(partition) == 9
    h = SourceHealth(**{n: 1 << i for i, n in enumerate(partition)}, counter_jumps=1 << 12,
                     lost_frames=1 << 13, timeouts=1 << 14, duplicates=1 << 15)
    assert h.frames_seen() == (1 << 9) - 1
    good = h.frames_ok + h.late_frames + h.resync_frames
    assert h.errors() == (1 << 9) - 1 - good + (1 << 12)


def test_a_monitor_is_by_default_synchronous_and_counts_no_duplicates(codec, packer):
    """SourceMonitor's defaults: a late frame is counted late and not used (only an
    asynchronous source takes late frames), and a second good frame in a period is no
    duplicate (only a once-per-cycle source counts them)."""
    from drivers.receiver import SourceMonitor

    m = SourceMonitor(codec.specs["LOAD_CELL"], TIMEOUT)
    f = _frames(packer, 4)
    assert not m.accept(codec, f[0].data, None, late=True)
    assert m.health.late_frames == 1 and m.latest is None
    assert m.accept(codec, f[1].data, None) and m.accept(codec, f[2].data, None)
    assert m.health.duplicates == 0 and m.latest.tension_N == pytest.approx(102.0, abs=0.015)


def test_silent_cycles_count_the_ticks_since_any_frame_from_power_up_on(rx, packer):
    """The service waits for a node while it has been silent no longer than its timeout:
    silent_cycles counts ticks from power-up, and any frame, even a bad one, restarts it."""
    m = rx["LOAD_CELL"]
    assert m.silent_cycles == 0
    for k in range(1, TIMEOUT + 2):
        rx.tick()
        assert m.silent_cycles == k
    rx.feed(_bad_crc(_frames(packer, 1)[0]))
    assert m.silent_cycles == 0


def test_the_first_good_frame_of_a_period_is_kept_beside_the_latest(rx, packer):
    """Of several good frames in one period, first_this_cycle is the first and latest the
    last (an EMCY error and its reset in one period: the error is not lost); a period of
    one frame has the two the same."""
    m = rx["LOAD_CELL"]
    f = _frames(packer, 5)
    for msg in f[:3]:
        rx.feed(msg)
    assert m.first_this_cycle.tension_N == pytest.approx(100.0, abs=0.015)
    assert m.latest.tension_N == pytest.approx(102.0, abs=0.015)
    rx.tick()
    rx.feed(f[3])
    assert m.first_this_cycle is m.latest and m.latest.tension_N == pytest.approx(103.0, abs=0.015)
