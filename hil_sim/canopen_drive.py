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

import struct
import threading
import time

import canopen
from canopen import objectdictionary as odmod
from canopen.sdo import SdoAbortedError

from drivers import canopen_plan as plan
from hil_sim.drives import Drive, DriveState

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
EMCY_OVERCURRENT = 0x2310
EMCY_DC_LINK_OVERVOLTAGE = 0x3210
EMCY_SENSOR = 0x7300
EMCY_HEARTBEAT = 0x8130
EMCY_FOLLOWING_ERROR = 0x8611

PDO_NOT_VALID = 1 << 31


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
                 clock=time.monotonic):
        self.network = network
        self.scaling = scaling or plan.Scaling()
        self.clock = clock
        self.name = name or f"drive {node_id}"
        self._lock = threading.RLock()
        self._eds = str(eds or plan.drive_eds_path())
        self.node = canopen.LocalNode(node_id, canopen.import_od(self._eds, node_id))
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
    def _od_value(self, index: int, subindex: int):
        od = self.node.object_dictionary[index]
        if not isinstance(od, odmod.ODVariable):
            od = od[subindex]
        return od.decode_raw(self.node.get_data(index, subindex))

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
                raise SdoAbortedError(0x06090032)
            if od.max is not None and value > od.max:
                raise SdoAbortedError(0x06090031)
        else:
            value = data
        if index == plan.MODES_OF_OPERATION and value not in (plan.MODE_PROFILE_VELOCITY, plan.MODE_CYCLIC_SYNC_VELOCITY):
            raise SdoAbortedError(0x06090030)
        if 0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00:
            self._check_mapping(index, subindex, value)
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

    def _check_mapping(self, index: int, subindex: int, value: int) -> None:
        comm = index - 0x200
        cob = self._od_value(comm, 1)
        if not cob & PDO_NOT_VALID:
            raise SdoAbortedError(0x06040043)  # mapping only while the PDO is disabled
        if subindex == 0:
            bits = 0
            for sub in range(1, value + 1):
                if sub not in self.node.object_dictionary[index]:
                    raise SdoAbortedError(0x06040042)
                entry = self._od_value(index, sub)
                obj_index, obj_sub, size = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
                try:
                    obj = self.node._find_object(obj_index, obj_sub)
                except SdoAbortedError:
                    raise SdoAbortedError(0x06040041) from None
                if not obj.pdo_mappable or size != len(obj) or (index < 0x1800 and not obj.writable):
                    raise SdoAbortedError(0x06040041)  # an RPDO maps only objects it may write
                bits += size
            if bits > 64:
                raise SdoAbortedError(0x06040042)
        elif self._od_value(index, 0) != 0:
            raise SdoAbortedError(0x06040043)  # entries only while the count is 0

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
        self._pdo_dirty = False

    def _on_rpdo(self, pdo_map) -> None:
        with self._lock:
            if not self._operational():
                return
            values = [(var.index, var.subindex, bytes(var.get_data())) for var in pdo_map.map]
            if pdo_map.trans_type is not None and pdo_map.trans_type <= 240:
                self._pending = values  # synchronous: takes effect at the next SYNC
            else:
                self._store(values)
                self._apply_command()

    def _store(self, values) -> None:
        for index, subindex, data in values:
            self.node.set_data(index, subindex, data)

    def _apply_command(self) -> None:
        if self._profile_dirty:
            self._apply_profile()
        cw = self._od_value(plan.CONTROL_WORD, 0)
        ours = cw & (0x0F | CW_FAULT_RESET)
        target = 0.0 if cw & CW_HALT else self.scaling.to_metres(self._od_value(plan.TARGET_VELOCITY, 0))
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
            for number, pdo_map in self.node.tpdo.map.items():
                if not pdo_map.enabled or pdo_map.trans_type is None or not 1 <= pdo_map.trans_type <= 240:
                    continue
                k = self._tpdo_counters.get(number, 0) + 1
                self._tpdo_counters[number] = k
                if k % pdo_map.trans_type:
                    continue
                for var in pdo_map.map:
                    var.set_data(self.node.get_data(var.index, var.subindex))
                pdo_map.transmit()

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
