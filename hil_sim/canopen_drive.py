"""The simulator's drive as a CANopen slave (issue 16): a ``canopen.LocalNode`` built from
the shipped CiA 402 EDS (``dbc/cia402_drive.eds``) on a ``canopen.Network``.

What it does, as a standard drive does:

- NMT slave: boot-up message on power-on and on a reset, pre-operational, then
  operational / stopped / pre-operational on the master's NMT commands; PDOs are sent
  and taken only when operational, SDO is served in pre-operational and operational.
  Reset communication restores the communication objects (0x1000-0x1FFF) to the EDS's
  values, reset node every object.
- SDO server (the library's), with the checks the library leaves out: read-only
  objects, value limits, 0x6060's supported modes, and PDO mapping only while the PDO is
  disabled, of mappable objects, within 64 bits. Whatever the master writes to the PDO
  communication and mapping objects is what the drive sends and takes from then on.
- Heartbeat producer at 0x1017's time (the library's thread), heartbeat consumer of the
  master per 0x1016 with the reaction of 0x6007 on its loss, EMCY on a fault and its
  reset, error register 0x1001 and error code 0x603F.
- The CiA 402 device state machine of ``hil_sim.drives.Drive`` (the same transitions
  the simulator's drives run today), driven by the control word 0x6040 , with 0x605A's quick stop options; the status word 0x6041
  is the drive's low byte plus bit 9 remote and bit 10 target reached.
- On SYNC: the RPDOs received since the last SYNC take effect (synchronous transmission
  types), then every synchronous TPDO due is sent from the object values, the position
  and velocity being the plant feedback last given to ``feed``.

Threads: the library calls the handlers on python-can's notifier thread; ``feed``,
``period`` and ``velocity_reference`` are called by the simulator's own; one lock
guards the state between them.
"""
from __future__ import annotations

import functools
import struct
import threading
import time

import can
import canopen
from canopen import objectdictionary as odmod
from canopen.sdo import SdoAbortedError

from drivers import canopen_plan as plan
from hil_sim.drives import Drive, DriveState

# CiA 301 SDO abort codes the drive gives beyond the library's
NOT_MAPPABLE, MAPPING_NOW, MAPPING_LENGTH = 0x06040041, 0x06040043, 0x06040042
VALUE_RANGE, VALUE_HIGH, VALUE_LOW = 0x06090030, 0x06090031, 0x06090032

# CiA 402 control word bits beyond the five the frames carry
CW_FAULT_RESET = 0x0080
CW_HALT = 0x0100
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400

# CiA 301 NMT command specifiers and states
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 1, 2, 128, 129, 130
STATE_INITIALISING, STATE_STOPPED, STATE_OPERATIONAL, STATE_PRE_OPERATIONAL = 0, 4, 5, 127

#: EMCY error codes the simulated drive raises (CiA 301 / CiA 402)
EMCY_GENERIC = 0x1000
EMCY_PDO_LENGTH = 0x8210  # PDO not processed: length error
EMCY_PDO_TOO_LONG = 0x8220  # PDO length exceeded
EMCY_OVERCURRENT = 0x2310
EMCY_DC_LINK_OVERVOLTAGE = 0x3210
EMCY_SENSOR = 0x7300
EMCY_HEARTBEAT = 0x8130
EMCY_FOLLOWING_ERROR = 0x8611

PDO_NOT_VALID = 1 << 31
#: the objects an RPDO writes that need no check beyond their type (stored directly)
_PLAIN_COMMAND_OBJECTS = frozenset((plan.CONTROL_WORD, plan.TARGET_VELOCITY))
#: NMT state -> the command that reaches it
_NMT_COMMAND_FOR = {STATE_OPERATIONAL: NMT_START, STATE_STOPPED: NMT_STOP,
                    STATE_PRE_OPERATIONAL: NMT_PRE_OPERATIONAL}


@functools.lru_cache(maxsize=32)
def _object_dictionary(eds: str, node_id: int):
    """The EDS parsed once per node ID (a parse is tens of milliseconds; the dictionary
    is only read, every drive keeps its values in its own ``LocalNode.data_store``)."""
    return canopen.import_od(eds, node_id)


def plan_configuration(node: int, consumer_ms: int = plan.DRIVE_CONSUMER_MS) -> dict[tuple[int, int], int]:
    """The values the network plan's start-up leaves in a drive (what
    ``drivers.canopen_master.CanopenMaster.configure`` writes): a drive commissioned once
    keeps them in its non-volatile memory (0x1010) and comes back from a reset with them."""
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


class SimBus:
    """A python-can bus stand-in for a ``canopen.Network`` inside the simulator (the
    library's "custom backend"): what the nodes send is collected in ``sent`` for the
    simulator to put on the real bus (or hand to the firmware in lockstep), and periodic
    transmissions (the heartbeat producers) are kept as tasks the simulator's own clock
    fires, so no library thread runs and a lockstep run stays deterministic."""

    def __init__(self, clock):
        self.clock = clock
        self.sent: list[can.Message] = []
        self.tasks: dict[int, SimPeriodic] = {}

    def send(self, msg: can.Message, timeout=None) -> None:
        self.sent.append(msg)

    def send_periodic(self, msg: can.Message, period: float, *args, **kwargs) -> SimPeriodic:
        task = SimPeriodic(self, msg, period, self.clock() + period)
        self.tasks[msg.arbitration_id] = task
        return task

    def take(self) -> list[can.Message]:
        out, self.sent = self.sent, []
        return out

    def due(self, now_s: float, silent=frozenset()) -> list[can.Message]:
        """The periodic frames due at ``now_s``, each task on its own period from its start
        (a heartbeat producer's first heartbeat one producer time after its boot-up);
        ``silent``: identifiers that are due but not sent (a node gone quiet)."""
        out = []
        for can_id, task in self.tasks.items():
            if now_s + 1e-9 >= task.next_s:
                task.next_s += task.period
                if task.next_s < now_s:  # fell far behind: from now on
                    task.next_s = now_s + task.period
                if can_id not in silent:
                    out.append(can.Message(arbitration_id=can_id, data=bytes(task.msg.data), is_extended_id=False))
        return out


class SimPeriodic:
    """One periodic transmission of ``SimBus`` (python-can's CyclicSendTask's interface)."""

    def __init__(self, bus: SimBus, msg: can.Message, period: float, first_s: float):
        self.bus, self.msg, self.period = bus, msg, period
        self.next_s = first_s

    def modify_data(self, msg: can.Message) -> None:
        self.msg = msg

    def stop(self) -> None:
        if self.bus.tasks.get(self.msg.arbitration_id) is self:
            del self.bus.tasks[self.msg.arbitration_id]


def error_register_bits(code: int) -> int:
    """The error register 0x1001 for an error code: bit 0 always, plus its class."""
    reg = 0x01
    reg |= {0x2: 0x02, 0x3: 0x04, 0x4: 0x08}.get(code >> 12, 0)
    if code & 0xFF00 == 0x8100:
        reg |= 0x10  # communication
    if code >> 12 == 0x8 and code & 0xFF00 != 0x8100:
        reg |= 0x20  # device profile (monitoring)
    return reg


class _Drive402(Drive):
    """``hil_sim.drives.Drive`` with 0x605A's quick stop option codes: 0 stops at once
    (switch on disabled), 1/2 (and 3/4) end in switch on disabled at standstill as the
    base class does, 5/6 (and 7/8) stay in quick stop active, from which enable
    operation resumes (transition 16)."""

    quick_stop_option = plan.DRIVE_QUICK_STOP_OPTION

    def command(self, control_word: int, target_velocity_mps: float) -> None:
        stays = self.quick_stop_option >= 5
        if stays and self.state == DriveState.QUICK_STOP_ACTIVE and control_word & 0x0F == 0x0F:
            self.cycles_since_command = 0
            self.target_mps = target_velocity_mps
            self.state = DriveState.OPERATION_ENABLED
            self._last_reset = bool(control_word & CW_FAULT_RESET)
            return
        super().command(control_word, target_velocity_mps)
        if self.state == DriveState.QUICK_STOP_ACTIVE and self.quick_stop_option == 0:
            self.state = DriveState.SWITCH_ON_DISABLED

    def period(self, dt: float, actual_velocity: float) -> None:
        before = self.state
        super().period(dt, actual_velocity)
        if (self.quick_stop_option >= 5 and before == DriveState.QUICK_STOP_ACTIVE
                and self.state == DriveState.SWITCH_ON_DISABLED):
            self.state = DriveState.QUICK_STOP_ACTIVE


class CanopenDrive:
    """One simulated CiA 402 drive on a ``canopen.Network``.

    In-process use: ``power_on()``; each period ``feed(position_m, velocity_mps)`` with
    the plant's feedback, ``period(dt, velocity_mps)``, then ``velocity_reference`` is
    what the drive's velocity loop tracks (m/s).
    """

    def __init__(self, network: canopen.Network, node_id: int, *, name: str = "", eds=None,
                 serial: int = 0, accel_max_mps2: float = 2.0, quick_stop_mps2: float = 5.0,
                 watchdog_cycles: int = 0, scaling: plan.Scaling | None = None,
                 clock=time.monotonic, stored: dict | None = None,
                 modes: tuple[int, ...] = (plan.MODE_PROFILE_VELOCITY, plan.MODE_CYCLIC_SYNC_VELOCITY)):
        self.network = network
        self.scaling = scaling or plan.Scaling()
        self.clock = clock
        self.name = name or f"drive {node_id}"
        self._lock = threading.RLock()
        self._eds = str(eds or plan.drive_eds_path())
        self.node = canopen.LocalNode(node_id, _object_dictionary(self._eds, node_id))
        #: (index, subindex) -> value its non-volatile memory holds (0x1010, store
        #: parameters): a drive commissioned once comes back from a reset with them
        self.stored: dict[tuple[int, int], int] = dict(stored or {})
        #: called with ``communication_only`` after each reset (the simulator restarts
        #: the position counter on a reset node)
        self.on_reset: list = []
        self.length_errors = 0  # RPDOs shorter than their mapping (EMCY 0x8210, not taken)
        self.modes = modes  # the modes of operation 0x6060 it supports
        self._tpdo_plan: list = []
        self._command_decoders = {i: self._od_var(i, 0).decode_raw for i in _PLAIN_COMMAND_OBJECTS}
        self.node_id = node_id
        self.serial = serial
        network.add_node(self.node)
        # NMT and SDO go through our handlers (state gating, resets, boot-up)
        network.unsubscribe(0, self.node.nmt.on_command)
        network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        network.subscribe(plan.NMT_COB_ID, self._on_nmt)
        network.subscribe(self.node.sdo.rx_cobid, self._on_sdo)
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)
        self._csv_accel = accel_max_mps2
        self.drive = _Drive402(self.name, accel_max_mps2, quick_stop_mps2,
                               watchdog_cycles if watchdog_cycles > 0 else 1 << 62)
        self.powered = False
        self.position_counts = 0
        self.velocity_counts = 0
        self.error_code = 0
        self.emcy_sent: list[tuple[int, int]] = []
        self.sync_count = 0
        self._pending: list[tuple[int, int, bytes]] = []
        self._command_due = False
        self._pdo_dirty = True
        self._profile_dirty = True
        self._subscribed: list[tuple[int, object]] = []
        self._sync_cob = plan.SYNC_COB_ID
        self._tpdo_counters: dict[int, int] = {}
        self._consumer: tuple[int, float] | None = None  # (node, timeout s)
        self._consumer_cb = None
        self._master_seen: float | None = None
        self.heartbeat_lost = False

    # ---- power and NMT --------------------------------------------------------------
    def power_on(self) -> None:
        """Power-up: every object to the EDS's values, boot-up, pre-operational."""
        with self._lock:
            self.powered = True
            self._reset(communication_only=False)

    def power_off(self) -> None:
        """The drive falls silent: no heartbeat, no answer to anything."""
        with self._lock:
            self.powered = False
            self.node.nmt.stop_heartbeat()
            self._unsubscribe_pdos()

    def reboot(self) -> None:
        """A power cycle (a drive's watchdog reset, a brown-out): boot-up again."""
        self.power_off()
        self.power_on()

    @property
    def nmt_state(self) -> str:
        return self.node.nmt.state

    def _reset(self, communication_only: bool) -> None:
        store = self.node.data_store
        for index in list(store):
            if not communication_only or 0x1000 <= index < 0x2000:
                del store[index]
        store.setdefault(0x1018, {})[4] = struct.pack("<L", self.serial)
        for (index, subindex), value in self.stored.items():
            if not communication_only or 0x1000 <= index < 0x2000:
                store.setdefault(index, {})[subindex] = self._od_var(index, subindex).encode_raw(value)
        if not communication_only:
            self.drive.state = DriveState.SWITCH_ON_DISABLED
            self.drive.target_mps = self.drive.velocity_reference = 0.0
            self.drive.injected_fault = False
            self.error_code = 0
            self._apply_profile()
        self._unsubscribe_pdos()
        self._pending = []
        self._pdo_dirty = True
        self._set_consumer(self._od_value(0x1016, 1))
        self._resubscribe_sync(self._od_value(0x1005, 0) & 0x7FF)
        self.heartbeat_lost = False
        nmt = self.node.nmt
        nmt.send_command(NMT_RESET_NODE)       # state INITIALISING: the boot-up message
        nmt.send_command(NMT_PRE_OPERATIONAL)  # heartbeat from 0x1017
        for callback in self.on_reset:
            callback(communication_only)

    def set_nmt(self, state: int) -> None:
        """Go to an NMT state (operational, stopped, pre-operational) as the master's
        command would take it there: what a commissioned drive that starts itself does."""
        with self._lock:
            self._on_nmt(plan.NMT_COB_ID, bytes([_NMT_COMMAND_FOR[state], self.node_id]), 0.0)

    @property
    def nmt_code(self) -> int:
        """The NMT state as the heartbeat carries it (0 boot-up, 4, 5, 127)."""
        return self.node.nmt._state

    def _on_nmt(self, can_id, data, timestamp) -> None:
        if not self.powered or len(data) != 2:
            return
        cmd, node = data[0], data[1]
        if node not in (0, self.node_id):
            return
        with self._lock:
            nmt = self.node.nmt
            if cmd in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
                self._reset(communication_only=cmd == NMT_RESET_COMMUNICATION)
            elif cmd == NMT_START:
                if self._pdo_dirty:
                    self._load_pdos()
                nmt.send_command(NMT_START)
            elif cmd in (NMT_STOP, NMT_PRE_OPERATIONAL):
                nmt.send_command(cmd)
                self._pending = []

    def _operational(self) -> bool:
        return self.powered and self.node.nmt._state == STATE_OPERATIONAL

    def _on_sdo(self, can_id, data, timestamp) -> None:
        # CiA 301: no SDO in stopped
        if self.powered and self.node.nmt._state in (STATE_PRE_OPERATIONAL, STATE_OPERATIONAL):
            with self._lock:
                self.node.sdo.on_request(can_id, data, timestamp)

    # ---- the object dictionary --------------------------------------------------------
    def _od_var(self, index: int, subindex: int):
        od = self.node.object_dictionary[index]
        return od if isinstance(od, odmod.ODVariable) else od[subindex]

    def _od_value(self, index: int, subindex: int):
        return self._od_var(index, subindex).decode_raw(self.node.get_data(index, subindex))

    def value(self, index: int, subindex: int = 0):
        """An object's value now (the computed ones too: status word, position...)."""
        with self._lock:
            return self._od_value(index, subindex)

    def set_value(self, index: int, subindex: int, value: int) -> None:
        """Write an object as a local write would (no SDO checks: a test's or a
        commissioning tool's direct change), with its side effects."""
        with self._lock:
            data = self._od_var(index, subindex).encode_raw(value)
            self.node.data_store.setdefault(index, {})[subindex] = data
            if index == 0x1016 and subindex == 1:
                self._set_consumer(value)
            if 0x1400 <= index < 0x1C00:
                self._pdo_dirty = True
            if index in (plan.PROFILE_ACCELERATION, plan.QUICK_STOP_DECELERATION, plan.MODES_OF_OPERATION,
                         plan.QUICK_STOP_OPTION):
                self._apply_profile()

    def configured(self) -> list[str]:
        """What keeps this drive's PDOs from being the network plan's (empty: they are)."""
        problems = []
        for comm, mapping, cob, entries in ((0x1400, 0x1600, plan.rpdo1_id(self.node_id), plan.RPDO1_MAP),
                                            (0x1800, 0x1A00, plan.tpdo1_id(self.node_id), plan.TPDO1_MAP)):
            if self.value(comm, 1) != cob:
                problems.append(f"0x{comm:04X}:01 = 0x{self.value(comm, 1):X}, not 0x{cob:X} (valid)")
            mapped = [self.value(mapping, k) for k in range(1, self.value(mapping, 0) + 1)]
            if mapped != [i << 16 | sub << 8 | bits for i, sub, bits in entries]:
                problems.append(f"0x{mapping:04X}: " + ", ".join(f"0x{m:08X}" for m in mapped))
            if self.value(comm, 2) != plan.TRANSMISSION_SYNC:
                problems.append(f"0x{comm:04X}:02 = {self.value(comm, 2)}, not synchronous")
        return problems

    def _on_read(self, index, subindex, od):
        if index == plan.STATUS_WORD:
            return self.status_word
        if index == plan.POSITION_ACTUAL:
            return self.position_counts
        if index == plan.VELOCITY_ACTUAL:
            return self.velocity_counts
        if index == plan.MODES_DISPLAY:
            return self._od_value(plan.MODES_OF_OPERATION, 0)
        if index == 0x1001:
            return error_register_bits(self.error_code) if self.error_code else 0
        if index == 0x603F:
            return self.error_code
        return None

    def _on_write(self, index, subindex, od, data) -> None:
        """Checks the library leaves out (raising aborts the SDO), then side effects."""
        if od.data_type in odmod.NUMBER_TYPES:
            value = od.decode_raw(data)
            if od.min is not None and value < od.min:
                raise SdoAbortedError(VALUE_LOW)
            if od.max is not None and value > od.max:
                raise SdoAbortedError(VALUE_HIGH)
        else:
            value = data
        if index == plan.MODES_OF_OPERATION and value not in self.modes:
            raise SdoAbortedError(VALUE_RANGE)
        if 0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00:
            self._check_mapping(index, subindex, value)
        if 0x1400 <= index < 0x1600 or 0x1800 <= index < 0x1A00:
            self._check_communication(index, subindex, value)
        if 0x1400 <= index < 0x1C00:  # a PDO's communication or mapping parameter
            self._pdo_dirty = True
        if index == 0x1016 and subindex == 1:
            self._set_consumer(value)
        if index == 0x1005:
            self._resubscribe_sync(value & 0x7FF)
        if index in (plan.CONTROL_WORD, plan.TARGET_VELOCITY):
            self._command_due = True
        if index == plan.QUICK_STOP_OPTION:
            self.drive.quick_stop_option = value
        if index in (plan.PROFILE_ACCELERATION, plan.QUICK_STOP_DECELERATION, plan.MODES_OF_OPERATION):
            self._profile_dirty = True

    def _check_communication(self, index: int, subindex: int, value: int) -> None:
        """CiA 301 on a PDO's communication parameter: its COB-ID changes only while the PDO
        is disabled (bit 31 set, before or in the write), and the transmission types 241 to
        251 are reserved."""
        if subindex == 1:
            now = self._od_value(index, 1)
            if not now & PDO_NOT_VALID and not value & PDO_NOT_VALID and (now & 0x7FF) != (value & 0x7FF):
                raise SdoAbortedError(VALUE_RANGE)
        elif subindex == 2 and 241 <= value <= 251:
            raise SdoAbortedError(VALUE_RANGE)

    def _check_mapping(self, index: int, subindex: int, value: int) -> None:
        comm = index - 0x200
        cob = self._od_value(comm, 1)
        if not cob & PDO_NOT_VALID:
            raise SdoAbortedError(MAPPING_NOW)  # mapping only while the PDO is disabled
        if subindex == 0:
            bits = 0
            for sub in range(1, value + 1):
                if sub not in self.node.object_dictionary[index]:
                    raise SdoAbortedError(MAPPING_LENGTH)
                entry = self._od_value(index, sub)
                obj_index, obj_sub, size = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
                try:
                    obj = self.node._find_object(obj_index, obj_sub)
                except SdoAbortedError:
                    raise SdoAbortedError(NOT_MAPPABLE) from None
                if not obj.pdo_mappable or size != len(obj) or (index < 0x1800 and not obj.writable):
                    raise SdoAbortedError(NOT_MAPPABLE)  # an RPDO maps only objects it may write
                bits += size
            if bits > 64:
                raise SdoAbortedError(MAPPING_LENGTH)
        elif self._od_value(index, 0) != 0:
            raise SdoAbortedError(MAPPING_NOW)  # entries only while the count is 0

    def _apply_profile(self) -> None:
        """The ramps from the profile objects: in profile velocity (3) 0x6083 (the base
        class has one rate, so 0x6084 is not told apart), in cyclic synchronous velocity
        (9) the drive's own limit, as the master's target is already a trajectory."""
        cpm = self.scaling.counts_per_m
        mode = self._od_value(plan.MODES_OF_OPERATION, 0)
        self.drive.accel_max = (self._od_value(plan.PROFILE_ACCELERATION, 0) / cpm
                                if mode == plan.MODE_PROFILE_VELOCITY else self._csv_accel)
        self.drive.quick_stop = self._od_value(plan.QUICK_STOP_DECELERATION, 0) / cpm
        self.drive.quick_stop_option = self._od_value(plan.QUICK_STOP_OPTION, 0)
        self._profile_dirty = False

    # ---- PDOs -----------------------------------------------------------------------------
    def _unsubscribe_pdos(self) -> None:
        for cob, callback in self._subscribed:
            if callback in self.network.subscribers.get(cob, []):
                self.network.unsubscribe(cob, callback)
        self._subscribed = []

    def _load_pdos(self) -> None:
        """Take the PDO configuration from the object dictionary (what the master wrote)."""
        self._unsubscribe_pdos()
        for pdo in (self.node.tpdo, self.node.rpdo):
            for pdo_map in pdo.map.values():
                pdo_map.callbacks = []
                pdo_map.read(from_od=False)  # the library subscribes enabled maps itself
                if pdo_map.enabled:
                    self._subscribed.append((pdo_map.cob_id, pdo_map.on_message))
        for pdo_map in self.node.rpdo.map.values():
            pdo_map.add_callback(self._on_rpdo)
        self._tpdo_counters = {}
        # the synchronous TPDOs as the map says them: (number, cob, every n SYNCs, entries),
        # built once here, so each SYNC packs the objects' values without the library's
        # per-variable bit work (whole objects: what _check_mapping lets through)
        self._tpdo_plan = []
        for number, pdo_map in self.node.tpdo.map.items():
            if pdo_map.enabled and pdo_map.trans_type is not None and 1 <= pdo_map.trans_type <= 240:
                entries = [(var.index, var.subindex, var.od) for var in pdo_map.map]
                whole = all(len(od) % 8 == 0 for _, _, od in entries)
                self._tpdo_plan.append((number, pdo_map, pdo_map.trans_type, entries if whole else None))
        self._pdo_dirty = False

    def _on_rpdo(self, pdo_map) -> None:
        with self._lock:
            if not self._operational():
                return
            if 8 * len(pdo_map.data) != pdo_map.length:
                # CiA 301: not processed, EMCY "PDO not processed due to length error" or
                # "PDO length exceeded" (a drive may take the mapped bytes of a longer one:
                # this one is strict)
                self.length_errors += 1
                self._emcy(EMCY_PDO_LENGTH if 8 * len(pdo_map.data) < pdo_map.length else EMCY_PDO_TOO_LONG)
                return
            values = [(var.index, var.subindex, bytes(var.get_data())) for var in pdo_map.map]
            if pdo_map.trans_type is not None and pdo_map.trans_type <= 240:
                self._pending = values  # synchronous: takes effect at the next SYNC
            else:
                self._store(values)
                self._apply_command()

    def _store(self, values) -> None:
        store = self.node.data_store
        for index, subindex, data in values:
            if index in _PLAIN_COMMAND_OBJECTS:  # no checks or side effects: stored as a write would
                store.setdefault(index, {})[subindex] = data
            else:
                self.node.set_data(index, subindex, data)

    def _raw(self, index: int, subindex: int, od) -> bytes:
        """An object's value as its PDO carries it: computed, stored, or the EDS's default."""
        value = self._on_read(index, subindex, od)
        if value is not None:
            return od.encode_raw(value)
        data = self.node.data_store.get(index, {}).get(subindex)
        return data if data is not None else self.node.get_data(index, subindex)

    def _command_value(self, index: int) -> int:
        """The control word or the target velocity as last written."""
        data = self.node.data_store.get(index, {}).get(0)
        return self._od_value(index, 0) if data is None else self._command_decoders[index](data)

    def _apply_command(self) -> None:
        if self._profile_dirty:
            self._apply_profile()
        cw = self._command_value(plan.CONTROL_WORD)
        ours = cw & (0x0F | CW_FAULT_RESET)
        target = 0.0 if cw & CW_HALT else self.scaling.to_metres(self._command_value(plan.TARGET_VELOCITY))
        was_fault = self.drive.state == DriveState.FAULT
        self.drive.command(ours, target)
        self._command_due = False
        if was_fault and self.drive.state != DriveState.FAULT:
            self._fault_cleared()

    def _resubscribe_sync(self, cob: int) -> None:
        if self._on_sync in self.network.subscribers.get(self._sync_cob, []):
            self.network.unsubscribe(self._sync_cob, self._on_sync)
        self._sync_cob = cob
        self.network.subscribe(cob, self._on_sync)

    def _on_sync(self, can_id, data, timestamp) -> None:
        with self._lock:
            self.check_heartbeat()
            if not self._operational():
                return
            if self._pdo_dirty:  # the master rewrote a PDO's parameters: they apply from this SYNC
                self._load_pdos()
            self.sync_count += 1
            if self._pending:
                self._store(self._pending)
                self._pending = []
                self._apply_command()
            elif self._command_due:
                self._apply_command()
            for number, pdo_map, every, entries in self._tpdo_plan:
                k = self._tpdo_counters.get(number, 0) + 1
                self._tpdo_counters[number] = k
                if k % every:
                    continue
                if entries is None:  # (a mapping of parts of bytes: the library packs it)
                    for var in pdo_map.map:
                        var.set_data(self.node.get_data(var.index, var.subindex))
                    pdo_map.transmit()
                else:
                    self.network.send_message(pdo_map.cob_id, b"".join(self._raw(i, sub, od) for i, sub, od in entries))

    # ---- heartbeat consumer and EMCY ---------------------------------------------------------
    def _set_consumer(self, value: int) -> None:
        if self._consumer_cb is not None:
            node = self._consumer[0]
            if self._consumer_cb in self.network.subscribers.get(plan.heartbeat_id(node), []):
                self.network.unsubscribe(plan.heartbeat_id(node), self._consumer_cb)
        self._consumer = self._consumer_cb = None
        self._master_seen = None
        node, ms = (value >> 16) & 0x7F, value & 0xFFFF
        if node and ms:
            self._consumer = (node, ms / 1000)
            self._consumer_cb = self._on_master_heartbeat
            self.network.subscribe(plan.heartbeat_id(node), self._consumer_cb)

    def _on_master_heartbeat(self, can_id, data, timestamp) -> None:
        with self._lock:
            self._master_seen = self.clock()
            self.heartbeat_lost = False

    def check_heartbeat(self) -> bool:
        """The consumer heartbeat of the master: on its loss (monitoring starts with the
        first heartbeat seen) EMCY 0x8130 and the reaction of 0x6007. True when lost."""
        with self._lock:
            if self._consumer is None or self._master_seen is None or self.heartbeat_lost or not self.powered:
                return self.heartbeat_lost
            if self.clock() - self._master_seen <= self._consumer[1]:
                return False
            self.heartbeat_lost = True
            option = self._od_value(plan.ABORT_CONNECTION_OPTION, 0)
            d = self.drive
            if option == plan.ABORT_FAULT:
                self.fault(EMCY_HEARTBEAT)
            else:
                self._emcy(EMCY_HEARTBEAT)
                if option == plan.ABORT_DISABLE_VOLTAGE and d.state != DriveState.FAULT:
                    d.state = DriveState.SWITCH_ON_DISABLED
                elif option == plan.ABORT_QUICK_STOP and d.state == DriveState.OPERATION_ENABLED:
                    d.state = DriveState.QUICK_STOP_ACTIVE
            return True

    def _emcy(self, code: int) -> None:
        register = error_register_bits(code)
        self.emcy_sent.append((code, register))
        if self.powered:
            self.node.emcy.send(code, register)

    def fault(self, code: int = EMCY_OVERCURRENT) -> None:
        """A drive fault: state FAULT, 0x603F and 0x1001 set, EMCY sent."""
        with self._lock:
            self.error_code = code
            self.drive.fault()
            self._emcy(code)

    def _fault_cleared(self) -> None:
        self.error_code = 0
        self.emcy_sent.append((0, 0))
        if self.powered:
            self.node.emcy.reset()

    # ---- the plant's side ------------------------------------------------------------------
    def feed_counts(self, position_counts: int, velocity_counts: int) -> None:
        """The encoder's feedback in the drive's own counts: what 0x6064 and 0x606C report."""
        with self._lock:
            self.position_counts = position_counts
            self.velocity_counts = velocity_counts

    def feed(self, position_m: float, velocity_mps: float) -> None:
        """The plant's feedback: what 0x6064 and 0x606C report from now on."""
        with self._lock:
            self.position_counts = self.scaling.to_counts(position_m)
            self.velocity_counts = self.scaling.to_counts(velocity_mps)

    def period(self, dt: float, actual_velocity_mps: float) -> None:
        """Once per period of the drive's clock: the consumer heartbeat, the state
        machine's ramps and watchdog."""
        with self._lock:
            self.check_heartbeat()
            if self._command_due:  # a control word or target written by SDO
                self._apply_command()
            if self._profile_dirty:
                self._apply_profile()
            self.drive.period(dt, actual_velocity_mps)
            if self.drive.state == DriveState.FAULT and not self.error_code:
                self.fault(EMCY_GENERIC)  # the simulator's fault injection (Drive.injected_fault)

    @property
    def velocity_reference(self) -> float:
        """What the velocity loop tracks, m/s."""
        with self._lock:
            return self.drive.velocity_reference

    @property
    def status_word(self) -> int:
        d = self.drive
        sw = d.status_word | SW_REMOTE
        if d.state == DriveState.OPERATION_ENABLED and d.velocity_reference == d.target_mps:
            sw |= SW_TARGET_REACHED
        return sw

    @property
    def state(self) -> DriveState:
        return self.drive.state
