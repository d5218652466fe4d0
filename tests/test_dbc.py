"""Every DBC in dbc/ loads strictly and follows the network's rules."""
from pathlib import Path

import cantools
import pytest

from drivers import dbc as dbcmod
from drivers.frames import FRAME_TYPES, field_names

DBC_FILES = sorted((Path(__file__).parent.parent / "dbc").glob("*.dbc"))


def _event_frame(database, message) -> bool:
    """A CANopen event frame (NMT, EMCY, SDO): no cycle time."""
    fid = message.frame_id
    return fid == 0 or 0x080 < fid < 0x100 or 0x580 < fid < 0x680


def _bits(signal):
    """Bit positions of an Intel signal (the only byte order we use)."""
    assert signal.byte_order == "little_endian", f"{signal.name}: use Intel byte order"
    return set(range(signal.start, signal.start + signal.length))


def test_there_is_a_dbc():
    assert DBC_FILES, "no DBC in dbc/"


@pytest.fixture(params=DBC_FILES, ids=lambda p: p.name)
def database(request):
    return cantools.database.load_file(str(request.param), strict=True)


def test_identifiers_are_standard_and_unique(database):
    ids = [m.frame_id for m in database.messages]
    assert len(ids) == len(set(ids))
    for m in database.messages:
        assert not m.is_extended_frame, m.name
        assert 0 <= m.frame_id <= 0x7FF, m.name
        assert m.length <= 8, f"{m.name}: classical CAN carries at most 8 bytes"


def test_signals_fit_and_do_not_overlap(database):
    for m in database.messages:
        used = set()
        for s in m.signals:
            bits = _bits(s)
            assert max(bits) < 8 * m.length, f"{m.name}.{s.name} runs past the frame"
            assert not used & bits, f"{m.name}.{s.name} overlaps another signal"
            used |= bits


def test_every_signal_is_documented_with_range(database):
    for m in database.messages:
        assert m.comment, f"{m.name}: frame comment missing (say why it is as it is)"
        if _event_frame(database, m):
            assert not m.cycle_time, f"{m.name}: an event frame has no cycle time"
        else:
            assert m.cycle_time, f"{m.name}: GenMsgCycleTime missing"
            assert m.cycle_time % 2 == 0, f"{m.name}: cycle time must be a multiple of 2 ms"
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name}: comment missing"
            assert s.minimum is not None and s.maximum is not None, f"{m.name}.{s.name}: range"
            assert s.minimum < s.maximum, f"{m.name}.{s.name}: empty range"
            raw = ((-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed
                   else (0, (1 << s.length) - 1))
            lo, hi = sorted(r * s.scale + s.offset for r in raw)
            eps = abs(s.scale) / 2
            assert lo - eps <= s.minimum and s.maximum <= hi + eps, \
                f"{m.name}.{s.name}: range [{s.minimum}, {s.maximum}] beyond its bits [{lo}, {hi}]"
            if s.scale != 1 or s.offset != 0:
                assert s.unit, f"{m.name}.{s.name}: a scaled signal needs a unit"


def test_safety_relevant_frames_carry_counter_and_crc(database):
    protected = 0
    for m in database.messages:
        names = {s.name: s for s in m.signals}
        if dbcmod.safety_relevant(database, m):
            protected += 1
            crc, counter = names.get("crc"), names.get("counter")
            assert crc and (crc.start, crc.length, crc.is_signed) == (0, 8, False), \
                f"{m.name}: CRC-8 must be byte 0 (the packer writes it there)"
            assert counter and (counter.start, counter.length) == (8, 4), \
                f"{m.name}: 4-bit alive counter must be bits 8-11"
            assert (crc.scale, crc.offset, counter.scale, counter.offset) == (1, 0, 1, 0)
        else:
            assert "crc" not in names and "counter" not in names, m.name
    assert protected >= 6


def test_every_frame_has_a_dataclass_matching_its_signals(database):
    for m in database.messages:
        assert m.name in FRAME_TYPES, f"{m.name}: no dataclass in drivers.frames"
        signals = {s.name for s in m.signals} - {"crc", "counter"}
        assert set(field_names(FRAME_TYPES[m.name])) == signals, m.name


def test_the_nodes_and_frames_the_design_needs():
    database = dbcmod.load_database()
    assert {"FIRMWARE", "ANGLE_SENSOR", "WINCH_SENSOR", "LOAD_CELL", "ACCELEROMETER",
            "DRIVE_X", "DRIVE_Y", "DRIVE_Z", "PENDANT"} <= {n.name for n in database.nodes}
    names = {m.name for m in database.messages}
    assert set(FRAME_TYPES) == names
    senders = {m.name: m.senders for m in database.messages}
    # every physical node sends its own frames
    assert senders["CABLE_ANGLE"] == ["ANGLE_SENSOR"]
    assert senders["DRIVE_Y_STATUS"] == ["DRIVE_Y"]
    assert senders["PENDANT"] == ["PENDANT"]
    assert all(senders[f"DRIVE_{a}_CMD"] == ["FIRMWARE"] for a in "XYZ")
