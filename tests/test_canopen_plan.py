"""The CANopen network plan (issue 16): its constants, the CANopen DBC, the shipped EDS
and the bus budget agree with each other."""
from __future__ import annotations

import re
from pathlib import Path

import canopen
import cantools

from drivers import canopen_plan as plan
from drivers.busload import compute_database
from drivers.dbc import default_dbc_path, load_database

ROOT = Path(__file__).parent.parent


def _db():
    return load_database(str(plan.canopen_dbc_path()))


def test_drive_pdos_sit_at_the_predefined_connection_set():
    db = _db()
    for axis, node in plan.DRIVE_NODES.items():
        assert db.get_message_by_name(f"DRIVE_{axis}_STATUS").frame_id == 0x180 + node
        assert db.get_message_by_name(f"DRIVE_{axis}_CMD").frame_id == 0x200 + node
        assert db.get_message_by_name(f"DRIVE_{axis}_TPDO2").frame_id == 0x280 + node
        assert db.get_message_by_name(f"DRIVE_{axis}_EMCY").frame_id == 0x80 + node
        assert db.get_message_by_name(f"DRIVE_{axis}_SDO_TX").frame_id == 0x580 + node
        assert db.get_message_by_name(f"DRIVE_{axis}_SDO_RX").frame_id == 0x600 + node
        assert db.get_message_by_name(f"HB_DRIVE_{axis}").frame_id == 0x700 + node
        # no CRC or counter on a standard drive's PDOs; the layouts are the plan's objects
        rpdo = db.get_message_by_name(f"DRIVE_{axis}_CMD")
        assert [(s.start, s.length, s.is_signed) for s in rpdo.signals] == [(0, 16, False), (16, 32, True)]
        tpdo = db.get_message_by_name(f"DRIVE_{axis}_STATUS")
        assert [(s.start, s.length) for s in tpdo.signals] == [(0, 16), (16, 32)]
        assert sum(bits for _, _, bits in plan.RPDO1_MAP) == 8 * rpdo.length
        assert sum(bits for _, _, bits in plan.TPDO1_MAP) == 8 * tpdo.length


def test_sensor_frames_keep_their_layout_and_e2e_at_their_nodes_tpdo1():
    old, new = cantools.database.load_file(str(default_dbc_path())), _db()
    for name, node in plan.SENSOR_NODES.items():
        a, b = old.get_message_by_name(name), new.get_message_by_name(name)
        assert b.frame_id == plan.tpdo1_id(node)
        assert [(s.name, s.start, s.length, s.scale, s.offset) for s in a.signals] == \
               [(s.name, s.start, s.length, s.scale, s.offset) for s in b.signals]
        assert b.cycle_time == a.cycle_time
    assert new.get_message_by_name("FW_STATUS").frame_id == plan.tpdo1_id(plan.FIRMWARE_NODE)
    assert new.get_message_by_name("FW_LOOP_STATS").frame_id == plan.tpdo2_id(plan.FIRMWARE_NODE)
    assert new.get_message_by_name("HB_FIRMWARE").frame_id == plan.heartbeat_id(plan.FIRMWARE_NODE)
    assert new.get_message_by_name("SYNC").frame_id == plan.SYNC_COB_ID


def test_no_node_collides():
    nodes = list(plan.DRIVE_NODES.values()) + list(plan.SENSOR_NODES.values()) + [plan.FIRMWARE_NODE]
    assert len(set(nodes)) == len(nodes) and all(1 <= n <= 127 for n in nodes)
    ids = [m.frame_id for m in _db().messages]
    assert len(ids) == len(set(ids))


def test_the_eds_loads_and_holds_the_plans_objects():
    od = canopen.import_od(str(plan.drive_eds_path()), 2)
    for index in (0x1000, 0x1001, 0x1005, 0x1016, 0x1017, 0x1018, 0x1400, 0x1401, 0x1600, 0x1601,
                  0x1800, 0x1801, 0x1A00, 0x1A01, 0x6007, 0x6040, 0x6041, 0x605A, 0x6060, 0x6061,
                  0x6064, 0x606C, 0x6083, 0x6084, 0x6085, 0x608F, 0x60FF):
        assert index in od, hex(index)
    assert od[0x1800][1].default == plan.tpdo1_id(2)
    assert od[0x1801][1].default == plan.tpdo2_id(2) | 0x80000000  # TPDO2 off by default
    entries = [od[0x1600][k].default for k in (1, 2)]
    assert entries == [i << 16 | s << 8 | b for i, s, b in plan.RPDO1_MAP]
    assert [od[0x1A00][k].default for k in (1, 2)] == [i << 16 | s << 8 | b for i, s, b in plan.TPDO1_MAP]
    for index in plan.CONTROL_WORD, plan.STATUS_WORD, plan.POSITION_ACTUAL, plan.VELOCITY_ACTUAL, plan.TARGET_VELOCITY:
        assert od[index].pdo_mappable
    assert not od[plan.STATUS_WORD].writable and od[plan.CONTROL_WORD].writable


def test_bus_load_within_budget_only_without_tpdo2():
    without = compute_database(_db(), 1_000_000)
    with_tpdo2 = compute_database(_db(), 1_000_000, optional=True)
    assert 55 < without.sustained_pct <= 65.0
    assert with_tpdo2.sustained_pct > 65.0  # why TPDO2 is disabled in the plan
    names = {name for name, *_ in without.frames}
    assert "DRIVE_X_TPDO2" not in names and "HB_FIRMWARE" in names and "DRIVE_X_EMCY" not in names
    # the README quotes the figures
    readme = (ROOT / "README.md").read_text()
    quoted = re.findall(r"bus load: (\d+\.\d) %.*(without|with) TPDO2", readme)
    assert (f"{without.sustained_pct:.1f}", "without") in quoted
    assert (f"{with_tpdo2.sustained_pct:.1f}", "with") in quoted


def test_scaling_counts():
    s = plan.Scaling(100_000)
    assert s.to_counts(0.12345) == 12345 and s.to_metres(-25000) == -0.25
