"""A simulated drive's SDO server (CiA 301 expedited transfers) over the object
dictionary of the shipped CiA 402 EDS: what the firmware's NMT master reads and writes
at start-up (identity, PDO parameters, mode, quick stop and abort options, heartbeat
times), with the aborts a drive gives (no such object, read-only, out of range, mapping
while the PDO is valid, an object it cannot map).

The simulator's drives have fixed PDO contents (the network plan's: RPDO1 control word +
target velocity, TPDO1 status word + position actual): a mapping entry other than those
is refused, as a drive with fixed mappings refuses it. ``hil_sim/canopen_drive.py`` is
the fully mappable slave on the ``canopen`` library, for the unit tests of the master.
"""
from __future__ import annotations

import canopen
from canopen import objectdictionary as odmod

from drivers import canopen_plan as plan

from .canopen_drive import PDO_NOT_VALID

# CiA 301 SDO abort codes
NO_OBJECT, NO_SUBINDEX, READ_ONLY, NOT_MAPPABLE, MAPPING_NOW = 0x06020000, 0x06090011, 0x06010002, 0x06040041, \
    0x06040043
VALUE_RANGE, VALUE_HIGH, VALUE_LOW, COMMAND_UNKNOWN = 0x06090030, 0x06090031, 0x06090032, 0x05040001
#: the simulator's drives' fixed PDO contents, by mapping object
FIXED_MAPS = {0x1600: plan.RPDO1_MAP, 0x1A00: plan.TPDO1_MAP, 0x1A01: plan.TPDO2_MAP}


def plan_configuration(node: int, consumer_ms: int = plan.DRIVE_CONSUMER_MS) -> dict[tuple[int, int], int]:
    """The values the network plan's start-up leaves in a drive (what
    ``drivers.canopen_master.CanopenMaster.configure`` writes)."""
    out = {(0x1400, 1): plan.rpdo1_id(node), (0x1400, 2): plan.TRANSMISSION_SYNC,
           (0x1401, 1): (plan.RPDO2_BASE + node) | PDO_NOT_VALID,
           (0x1800, 1): plan.tpdo1_id(node), (0x1800, 2): plan.TRANSMISSION_SYNC,
           (0x1801, 1): plan.tpdo2_id(node) | (0 if plan.TPDO2_ENABLED else PDO_NOT_VALID),
           (plan.MODES_OF_OPERATION, 0): plan.MODE_CYCLIC_SYNC_VELOCITY,
           (plan.QUICK_STOP_OPTION, 0): plan.DRIVE_QUICK_STOP_OPTION,
           (plan.ABORT_CONNECTION_OPTION, 0): plan.DRIVE_ABORT_OPTION,
           (0x1017, 0): plan.DRIVE_HEARTBEAT_MS, (0x1016, 1): plan.FIRMWARE_NODE << 16 | consumer_ms}
    for mapping, entries in ((0x1600, plan.RPDO1_MAP), (0x1A00, plan.TPDO1_MAP)):
        out[(mapping, 0)] = len(entries)
        for k, (index, sub, bits) in enumerate(entries, 1):
            out[(mapping, k)] = index << 16 | sub << 8 | bits
    return out


class SdoServer:
    """One drive's object dictionary (values as integers) and its SDO server. ``stored``:
    the values its non-volatile memory holds (0x1010, store parameters: a drive
    commissioned once comes back from a reset with them), over the EDS's defaults."""

    def __init__(self, node_id: int, live=None, eds=None, stored: dict | None = None):
        self.node_id = node_id
        self.od = canopen.import_od(str(eds or plan.drive_eds_path()), node_id)
        #: (index, subindex) -> value for the objects the drive computes (status word, position...)
        self.live = live or (lambda index, subindex: None)
        self.stored = dict(stored or {})
        self.values: dict[tuple[int, int], int] = {}
        self.reset(communication_only=False)

    def _entries(self):
        for obj in self.od.values():
            if isinstance(obj, odmod.ODVariable):
                yield obj.index, 0, obj
            else:
                for sub in obj.subindices.values():
                    yield obj.index, sub.subindex, sub

    def reset(self, communication_only: bool) -> None:
        """NMT reset communication (0x1000-0x1FFF back to the EDS's) or reset node (all)."""
        for index, sub, var in self._entries():
            if not communication_only or 0x1000 <= index < 0x2000:
                default = var.default if isinstance(var.default, int) else 0
                self.values[(index, sub)] = self.stored.get((index, sub), default)

    def value(self, index: int, subindex: int = 0) -> int:
        return self.values[(index, subindex)]

    def _var(self, index: int, subindex: int):
        if index not in self.od:
            raise _Abort(NO_OBJECT)
        obj = self.od[index]
        if isinstance(obj, odmod.ODVariable):
            if subindex != 0:
                raise _Abort(NO_SUBINDEX)
            return obj
        if subindex not in obj.subindices:
            raise _Abort(NO_SUBINDEX)
        return obj[subindex]

    def request(self, data: bytes) -> bytes:
        """One SDO request (8 bytes) -> its response (8 bytes)."""
        data = bytes(data).ljust(8, b"\0")
        ccs, index, subindex = data[0] >> 5, int.from_bytes(data[1:3], "little"), data[3]
        try:
            if ccs == 2:    # initiate upload
                var = self._var(index, subindex)
                live = self.live(index, subindex)
                value = live if live is not None else self.values[(index, subindex)]
                size = max(1, len(var) // 8)
                raw = int(value) & ((1 << (8 * size)) - 1)
                return bytes([0x43 | (4 - size) << 2, *data[1:4]]) + raw.to_bytes(4, "little")
            if ccs == 1 and data[0] & 0x02:  # initiate download, expedited
                var = self._var(index, subindex)
                size = 4 - (data[0] >> 2 & 0x03) if data[0] & 0x01 else max(1, len(var) // 8)
                raw = int.from_bytes(data[4:4 + size], "little")
                self._write(index, subindex, var, raw)
                return bytes([0x60, *data[1:4], 0, 0, 0, 0])
            raise _Abort(COMMAND_UNKNOWN)
        except _Abort as abort:
            return bytes([0x80, *data[1:4]]) + abort.code.to_bytes(4, "little")

    def _write(self, index: int, subindex: int, var, raw: int) -> None:
        if not var.writable:
            raise _Abort(READ_ONLY)
        bits = len(var)
        value = raw - (1 << bits) if var.data_type in odmod.SIGNED_TYPES and raw >> (bits - 1) & 1 else raw
        if var.min is not None and value < var.min:
            raise _Abort(VALUE_LOW)
        if var.max is not None and value > var.max:
            raise _Abort(VALUE_HIGH)
        if index == plan.MODES_OF_OPERATION and value not in (plan.MODE_PROFILE_VELOCITY,
                                                              plan.MODE_CYCLIC_SYNC_VELOCITY):
            raise _Abort(VALUE_RANGE)
        if 0x1600 <= index <= 0x1601 or 0x1A00 <= index <= 0x1A01:  # a PDO's mapping
            if self.values[(index - 0x200, 1)] & PDO_NOT_VALID == 0:
                raise _Abort(MAPPING_NOW)  # mapping only while the PDO is disabled
            fixed = [i << 16 | sub << 8 | bits for i, sub, bits in FIXED_MAPS.get(index, ())]
            if (value > len(fixed)) if subindex == 0 else (subindex > len(fixed) or value != fixed[subindex - 1]):
                raise _Abort(NOT_MAPPABLE)
        self.values[(index, subindex)] = value

    def configured(self) -> list[str]:
        """What keeps this drive's PDOs from being the plan's (empty: they are)."""
        problems = []
        for comm, mapping, cob in ((0x1400, 0x1600, plan.rpdo1_id(self.node_id)),
                                   (0x1800, 0x1A00, plan.tpdo1_id(self.node_id))):
            if self.value(comm, 1) != cob:
                problems.append(f"0x{comm:04X}:01 = 0x{self.value(comm, 1):X}, not 0x{cob:X} (valid)")
            if self.value(mapping, 0) != len(FIXED_MAPS[mapping]):
                problems.append(f"0x{mapping:04X}:00 = {self.value(mapping, 0)}")
            if self.value(comm, 2) != plan.TRANSMISSION_SYNC:
                problems.append(f"0x{comm:04X}:02 = {self.value(comm, 2)}, not synchronous")
        return problems


class _Abort(Exception):
    def __init__(self, code: int):
        super().__init__(f"SDO abort 0x{code:08X}")
        self.code = code
