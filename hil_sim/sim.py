"""The simulator core: one period (the DBC's SYNC period) at a time, no I/O.

``on_frame`` takes what arrives from the firmware (drive commands, through
the receive checks); ``period`` advances the physics by one period and returns
the frames every node answers the SYNC with, after the fault injectors. The
loop in ``runner`` puts this on a bus, in lockstep or in real time.
"""
from __future__ import annotations

import dataclasses
import math
import random
from collections import defaultdict, deque
from dataclasses import dataclass

import can

from drivers import canopen_plan as plan
from drivers.codec import Codec, Packer, signal_range
from drivers.dbc import PERIOD_S
from drivers.frames import (
    CW_ENABLE_OPERATION,
    DRIVE_COMMANDS,
    DrivePdoCommand,
    DrivePdoStatus,
    Emcy,
    Heartbeat,
    ModeRequest,
    Pendant,
    StatusWord,
)
from drivers.receiver import Receiver
from firmware.units import G

from .canopen_drive import (
    EMCY_GENERIC,
    EMCY_HEARTBEAT,
    NMT_PRE_OPERATIONAL,
    NMT_RESET_COMMUNICATION,
    NMT_RESET_NODE,
    NMT_START,
    NMT_STOP,
    STATE_INITIALISING,
    STATE_OPERATIONAL,
    STATE_PRE_OPERATIONAL,
    STATE_STOPPED,
    error_register_bits,
)
from .drives import Drive, DriveState, Feedback, VelocityLoop
from .operator_model import Operator
from .plant import Plant
from .scenario import ANALOGUE, Scenario
from .sdo_server import PDO_NOT_VALID, SdoServer, plan_configuration
from .sensors import LOAD_CELL_RATING_N, Sensors

#: a drive that follows the bus's commands says so (CiA 402 status word bit 9)
_REMOTE = int(StatusWord.REMOTE)
#: CiA 301 NMT heartbeat states (the command specifiers are canopen_drive's too)
BOOT_UP, STOPPED, OPERATIONAL, PRE_OPERATIONAL = STATE_INITIALISING, STATE_STOPPED, STATE_OPERATIONAL, \
    STATE_PRE_OPERATIONAL
#: the simulated drives' serial numbers (0x1018:04): this plus the node ID
SERIAL_BASE = 0x51A0_0000
#: the nodes' heartbeats (the firmware's is its own)
NODE_HEARTBEATS = ("HB_DRIVE_X", "HB_DRIVE_Y", "HB_DRIVE_Z", "HB_ANGLE_SENSOR", "HB_WINCH_SENSOR", "HB_LOAD_CELL",
                   "HB_ACCELEROMETER", "HB_PENDANT")
SUBSTEPS = 2  # RK4 at 1 ms: (omega h)^4 is tiny for the pendulum and the 15 Hz drive loops
#: with the elastic rope, more sub-steps when its axial mode would have omega h above this:
#: RK4's numerical damping of a mode is about (omega h)^5 / 144 of critical and its frequency
#: error (omega h)^4 / 120, 2e-4 and 5e-4 at 0.5 (45 kg on 1.25 m with the drum free: 0.24)
OMEGA_H_MAX = 0.5
_MODES = {"none": ModeRequest.NONE, "idle": ModeRequest.IDLE,
          "cooperation": ModeRequest.COOPERATION, "autonomous": ModeRequest.AUTONOMOUS}


@dataclass
class PendantState:
    deadman: bool
    mode: int
    float_on: bool
    fault_reset: bool = False
    stop: bool = False
    target_x_m: float = 1.65
    target_y_m: float = 1.075
    target_length_m: float = 0.0  # none: the winch holds its length


def rails(codec: Codec) -> dict[str, tuple[tuple[str, float, float], ...]]:
    """(field, lowest, highest) of every signal of every frame: its DBC range."""
    return {name: tuple((f, *signal_range(spec.message.get_signal_by_name(f))) for f in spec.fields)
            for name, spec in codec.specs.items()}


def rope_parameters(scenario: Scenario) -> dict[str, float]:
    """The plant's elastic-rope arguments from [rope] and [load_cell] (empty: rigid cable)."""
    r = scenario.rope
    if not r.elastic:
        return {}
    area_m2 = r.metallic_factor * (r.diameter_mm * 1e-3) ** 2
    return {"rope_EA_N": r.modulus_GPa * 1e9 * area_m2,
            "loadcell_stiffness_Npm": LOAD_CELL_RATING_N / (scenario.load_cell.full_scale_deflection_mm * 1e-3),
            "rope_damping_ratio": r.damping_ratio,
            # pivot to attachment is rope; attachment to the centre of mass does not stretch
            "rope_rigid_m": scenario.payload.cm_offset_m}


class Simulator:
    def __init__(self, scenario: Scenario, codec: Codec | None = None):
        self.sc = scenario
        self.codec = codec or Codec()
        self.packer = Packer(self.codec)
        self.rng = random.Random(scenario.run.seed)
        p, g, d = scenario.payload, scenario.gantry, scenario.drives
        self.base_mass = p.mass_kg
        self.plant = Plant.hanging(p.mass_kg, p.cable_length_m + p.cm_offset_m, g.x_m, g.y_m,
                                   cart_mass_x_kg=g.mass_x_kg, cart_mass_y_kg=g.mass_y_kg,
                                   friction_x_Nspm=g.friction_x_Nspm, friction_y_Nspm=g.friction_y_Nspm,
                                   hold_carts=g.hold_carts, coulomb_x_N=g.coulomb_x_N,
                                   coulomb_y_N=g.coulomb_y_N, rolling_coefficient=g.rolling_coefficient,
                                   breakaway_ratio=g.breakaway_ratio, winch_mass_kg=d.winch_mass_kg,
                                   winch_friction_Nspm=d.winch_friction_Nspm, winch_coulomb_N=d.winch_coulomb_N,
                                   **rope_parameters(scenario))
        self.substeps = SUBSTEPS  # the last period's
        self.sensors = Sensors(scenario, self.plant, PERIOD_S, self.rng)
        wd = max(1, round(d.watchdog_s / PERIOD_S))
        self.drives = {a: Drive(a, d.winch_accel_max_mps2 if a == "Z" else d.accel_max_mps2,
                                d.quick_stop_mps2, wd) for a in "XYZ"}
        self.loops = {"X": VelocityLoop(g.mass_x_kg + p.mass_kg, d.bandwidth_hz, d.force_max_N),
                      "Y": VelocityLoop(g.mass_y_kg + p.mass_kg, d.bandwidth_hz, d.force_max_N)}
        # the winch's loop is tuned on its drum inertia with the payload, and holds the load
        # at power-up (its integral at the weight: the brake handed the load over)
        self.winch_loop = VelocityLoop(d.winch_mass_kg + p.mass_kg, d.winch_bandwidth_hz, d.winch_force_max_N,
                                       hold_N=-p.mass_kg * G)
        s = self.plant.s
        self.feedback = {"X": Feedback(d.cart_count_m, PERIOD_S, s.cx, d.feedback_delay_cycles),
                         "Y": Feedback(d.cart_count_m, PERIOD_S, s.cy, d.feedback_delay_cycles),
                         "Z": Feedback(d.winch_count_m, PERIOD_S, s.length_m - p.cm_offset_m,
                                       d.feedback_delay_cycles)}
        #: metres per count of each drive's position and velocity objects (its encoder)
        self.count_m = {"X": d.cart_count_m, "Y": d.cart_count_m, "Z": d.winch_count_m}
        self.operator = Operator(scenario.operator, PERIOD_S)
        sdo_rx = tuple(f"DRIVE_{a}_SDO_RX" for a in "XYZ")
        self.receiver = Receiver(self.codec, {n: 1_000_000 for n in (*DRIVE_COMMANDS, "HB_FIRMWARE", "NMT", *sdo_rx)})
        # the drives as CANopen nodes: configured and started (what the firmware's NMT
        # master does at start-up), their NMT states, the heartbeat they consume
        self.nmt = {a: OPERATIONAL for a in "XYZ"}
        self._boot_up: set[str] = set()         # a boot-up message due at the next SYNC
        self._count_zero = {a: 0 for a in "XYZ"}  # position counted from here (a reset restarts it)
        self._emcys: list[tuple[str, int]] = []  # (axis, error code) due at the next SYNC
        self._was_fault = {a: False for a in "XYZ"}
        self._master_seen: int | None = None     # the period the firmware's heartbeat last came
        self._master_lost = False
        # each drive's object dictionary and SDO server, commissioned with the network plan's
        # values (stored: a reset brings them back, as 0x1010 does on a real drive)
        consumer_ms = round(d.heartbeat_consumer_s * 1000)
        # (its quick stop, 0x6085, in its counts/s^2: the scenario's deceleration until written)
        self.sdo = {a: SdoServer(n, self._live(a), stored={**plan_configuration(n, consumer_ms),
                                                           (plan.QUICK_STOP_DECELERATION, 0):
                                                               round(d.quick_stop_mps2 / self.count_m[a]),
                                                           (0x1018, 4): SERIAL_BASE + n})
                    for a, n in plan.DRIVE_NODES.items()}
        self._rebooted: set[int] = set()          # the drive_reboot faults already acted on
        #: (physics time of the first SYNC with a counter, the last counter, periods since)
        self._sync_grid: tuple[float, int, int] | None = None
        self._hb_specs = [(name, self.codec.specs[name]) for name in NODE_HEARTBEATS]
        pd = scenario.pendant
        self.pendant = PendantState(pd.deadman, _MODES[pd.mode], pd.float_on,
                                    target_x_m=g.x_m, target_y_m=g.y_m)
        self._events = sorted(scenario.pendant_events, key=lambda e: e.at_s)
        self._next_event = 0
        self.cycle = 0  # physics periods
        self.syncs = 0  # SYNCs answered (the slow frames are scheduled on these)
        self.t_s = 0.0
        self.operator_force = (0.0, 0.0, 0.0)
        self._last_sent: dict[str, can.Message] = {}
        self._delayed: deque = deque()
        self._stuck: dict[str, object] = {}
        #: each node's last frames, for the "old" fault (a bounded window)
        self._history: dict[str, deque] = defaultdict(lambda: deque(maxlen=64))
        self._rails = rails(self.codec)
        self.frames_sent = 0
        self.frames_dropped = 0

    # -- input ------------------------------------------------------------------------------
    def on_frame(self, msg: can.Message) -> list[can.Message]:
        """A frame from the firmware; returns what the nodes answer at once (SDO
        responses, boot-ups), which the bus loop sends."""
        name = self.receiver.feed(msg)
        if name is None:
            return []
        frame = self.receiver[name].latest
        if name == "HB_FIRMWARE":
            self._master_seen, self._master_lost = self.cycle, False
        elif name == "NMT":
            out = []
            for axis, node in plan.DRIVE_NODES.items():
                if frame.node_id in (0, node):
                    out += self._nmt_command(axis, frame.command)
            return out
        elif name.endswith("_SDO_RX"):
            axis = name[6]
            if self.nmt[axis] not in (PRE_OPERATIONAL, OPERATIONAL):
                return []  # no SDO in stopped
            response = self.sdo[axis].request(msg.data)
            self.drives[axis].quick_stop_option = self.sdo[axis].value(plan.QUICK_STOP_OPTION)
            self.drives[axis].quick_stop = self.sdo[axis].value(plan.QUICK_STOP_DECELERATION) * self.count_m[axis]
            spec = self.codec.specs[f"DRIVE_{axis}_SDO_TX"]
            return [can.Message(arbitration_id=spec.frame_id, data=response, is_extended_id=False)]
        elif self._pdo_valid(name[6], 0x1400):  # RPDO1 (counts/s), taken only when operational
            axis = name[6]
            self.drives[axis].command(frame.control_word, frame.target_velocity * self.count_m[axis])
        return []

    def _live(self, axis: str):
        """The objects a drive computes, as its SDO server reads them."""
        def live(index: int, subindex: int):
            d = self.drives[axis]
            if index == plan.STATUS_WORD:
                return d.status_word | _REMOTE
            if index == plan.POSITION_ACTUAL:
                return self.feedback[axis].counts() - self._count_zero[axis]
            if index == plan.MODES_DISPLAY:
                return self.sdo[axis].value(plan.MODES_OF_OPERATION)
            if index == 0x603F:
                return EMCY_GENERIC if d.state == DriveState.FAULT else 0
            if index == 0x1001:
                return error_register_bits(EMCY_GENERIC) if d.state == DriveState.FAULT else 0
            return None
        return live

    def _pdo_valid(self, axis: str, comm: int) -> bool:
        return self.nmt[axis] == OPERATIONAL and not self.sdo[axis].value(comm, 1) & PDO_NOT_VALID

    def _consumer_cycles(self, axis: str) -> int | None:
        """The drive's consumer time of the firmware's heartbeat (0x1016:01), in periods."""
        value = self.sdo[axis].value(0x1016, 1)
        if (value >> 16) & 0x7F != plan.FIRMWARE_NODE or not value & 0xFFFF:
            return None
        return max(1, round((value & 0xFFFF) / 1000 / PERIOD_S))

    def _nmt_command(self, axis: str, command: int) -> list[can.Message]:
        if command == NMT_RESET_NODE:
            self.reboot(axis)
        elif command == NMT_RESET_COMMUNICATION:
            self.sdo[axis].reset(communication_only=True)
            self.nmt[axis] = PRE_OPERATIONAL
            self._boot_up.add(axis)
        elif command == NMT_START:
            self.nmt[axis] = OPERATIONAL
        elif command == NMT_STOP:
            self.nmt[axis] = STOPPED
        elif command == NMT_PRE_OPERATIONAL:
            self.nmt[axis] = PRE_OPERATIONAL
        return self._boot_ups()

    def _boot_ups(self) -> list[can.Message]:
        """The boot-up messages due (a node sends its at once, SYNC or not)."""
        out = [self.packer.pack(f"HB_DRIVE_{a}", Heartbeat(BOOT_UP)) for a in sorted(self._boot_up)]
        self._boot_up.clear()
        return out

    def reboot(self, axis: str) -> None:
        """A drive resets (a brown-out, its own watchdog): its state machine and position
        counter start again, it sends its boot-up and waits pre-operational (no PDOs)
        for the NMT master's start."""
        d = self.drives[axis]
        d.state, d.target_mps, d.velocity_reference = DriveState.SWITCH_ON_DISABLED, 0.0, 0.0
        self._count_zero[axis] = self.feedback[axis].counts()
        self.sdo[axis].reset(communication_only=False)
        d.quick_stop = self.sdo[axis].value(plan.QUICK_STOP_DECELERATION) * self.count_m[axis]  # as stored
        self.nmt[axis] = PRE_OPERATIONAL
        self._boot_up.add(axis)

    # -- one period ----------------------------------------------------------------------
    def _apply_pendant_events(self) -> None:
        on = {"on": True, "off": False}
        while self._next_event < len(self._events) and self._events[self._next_event].at_s <= self.t_s + 1e-9:
            e = self._events[self._next_event]
            p = self.pendant
            if e.deadman != "keep":
                p.deadman = on[e.deadman]
            if e.mode != "keep":
                p.mode = _MODES[e.mode]
            if e.float_on != "keep":
                p.float_on = on[e.float_on]
            if e.fault_reset != "keep":
                p.fault_reset = on[e.fault_reset]
            if e.stop != "keep":
                p.stop = on[e.stop]
            if not math.isnan(e.target_x_m):
                p.target_x_m = e.target_x_m
            if not math.isnan(e.target_y_m):
                p.target_y_m = e.target_y_m
            if not math.isnan(e.target_length_m):
                p.target_length_m = e.target_length_m
            self._next_event += 1

    def _active(self, kind: str):
        return [f for f in self.sc.faults if f.kind == kind and f.active(self.t_s)]

    def advance(self) -> None:
        """Physics and drives over one period."""
        plant, s = self.plant, self.plant.s
        overload = sum(f.extra_mass_kg for f in self._active("overload"))
        plant.m = self.base_mass + overload
        for k, f in enumerate(self.sc.faults):
            if f.kind == "drive_fault":
                self.drives[f.source].injected_fault = f.active(self.t_s)
            if f.kind == "drive_stall":
                self.drives[f.source].stalled = f.active(self.t_s)
            if f.kind == "drive_reboot" and f.active(self.t_s) and k not in self._rebooted:
                self._rebooted.add(k)
                self.reboot(f.source)
        self._consume_master_heartbeat()
        velocities = {"X": s.vcx, "Y": s.vcy, "Z": s.length_rate_mps}
        before = {axis: drive.velocity_reference for axis, drive in self.drives.items()}
        for axis, drive in self.drives.items():
            drive.period(PERIOD_S, velocities[axis])
        # a drive in cyclic synchronous velocity interpolates its setpoint over the SYNC
        # period (CiA 402's interpolation period, 0x60C2) rather than stepping it
        ramp = {axis: (before[axis], drive.velocity_reference - before[axis])
                for axis, drive in self.drives.items()}
        fop = self.operator.force(self.t_s, (s.vpx, s.vpy, s.vpz))
        slack = self._active("slack")
        if slack:
            fop = (fop[0], fop[1], fop[2] + plant.m * G + slack[0].extra_force_N)
        self.operator_force = fop
        n = SUBSTEPS
        if plant.elastic:
            n = max(SUBSTEPS, math.ceil(plant.axial_omega() * PERIOD_S / OMEGA_H_MAX))
        self.substeps = n
        h = PERIOD_S / n
        for k in range(n):
            part = (k + 1) / n
            ref = {axis: v0 + dv * part for axis, (v0, dv) in ramp.items()}
            fx = self.loops["X"].force(ref["X"], s.vcx, h)
            fy = self.loops["Y"].force(ref["Y"], s.vcy, h)
            fw = self.winch_loop.force(ref["Z"], s.length_rate_mps, h)
            plant.step(h, fx, fy, 0.0, fop, winch_force_N=fw)
        self.cycle += 1
        self.t_s = self.cycle * PERIOD_S

    def _consume_master_heartbeat(self) -> None:
        """The drives' consumer heartbeat of the firmware (from the first one heard):
        lost, each drive does what its 0x6007 says, a quick stop, and sends EMCY 0x8130."""
        if self._master_seen is None or self._master_lost:
            return
        late = [a for a in self.drives if (c := self._consumer_cycles(a)) is not None
                and self.cycle - self._master_seen > c]
        if not late:
            return
        self._master_lost = True
        for axis in late:
            d = self.drives[axis]
            if self.nmt[axis] != OPERATIONAL:
                continue
            option = self.sdo[axis].value(plan.ABORT_CONNECTION_OPTION)  # 0x6007
            if option == plan.ABORT_FAULT:
                d.fault()
            elif option == plan.ABORT_DISABLE_VOLTAGE and d.state != DriveState.FAULT:
                d.state = DriveState.SWITCH_ON_DISABLED
            elif option == plan.ABORT_QUICK_STOP and d.state == DriveState.OPERATION_ENABLED:
                d.state = DriveState.QUICK_STOP_ACTIVE
            self._emcys.append((axis, EMCY_HEARTBEAT))

    def _canopen_frames(self) -> dict[str, object]:
        """This SYNC's heartbeats that are due (each node's own timer, here on the SYNCs),
        boot-ups, and EMCYs (a drive entering or leaving its fault)."""
        out: dict[str, object] = {}
        for axis, d in self.drives.items():
            fault = d.state == DriveState.FAULT
            if fault != self._was_fault[axis]:
                self._emcys.append((axis, EMCY_GENERIC if fault else 0))
                self._was_fault[axis] = fault
        silent = {f.source for f in self._active("heartbeat_loss")}
        for name, spec in self._hb_specs:
            axis = name[9] if name.startswith("HB_DRIVE_") else None
            if axis in self._boot_up:
                out[name] = Heartbeat(BOOT_UP)
            elif spec.schedule.due(self.syncs - 1) and axis not in silent \
                    and (axis is None or self.sdo[axis].value(0x1017)):  # producer time 0: none
                out[name] = Heartbeat(self.nmt[axis] if axis else OPERATIONAL)
        self._boot_up.clear()
        for axis, code in self._emcys:
            out[f"DRIVE_{axis}_EMCY"] = Emcy(code, error_register_bits(code) if code else 0, 0)
        self._emcys.clear()
        return out

    def _frame_contents(self) -> dict[str, object]:
        """Every node's frame contents for this SYNC, after the sensor faults."""
        sen = self.sensors
        drift = {f.source: f.drift_per_s * (self.t_s - f.start_s) for f in self._active("drift")}
        frames = {
            "CABLE_ANGLE": sen.cable_angle(self.t_s, drift.get("CABLE_ANGLE", 0.0)),
            "WINCH_SENSOR": sen.winch(drift.get("WINCH_SENSOR", 0.0)),
            "LOAD_CELL": sen.load_cell(drift.get("LOAD_CELL", 0.0)),
            "ACCELEROMETER": sen.accelerometer(drift.get("ACCELEROMETER", 0.0), self.t_s),
            # TPDO1, sent only when operational (NMT)
            **{f"DRIVE_{a}_STATUS": DrivePdoStatus(self.drives[a].status_word | _REMOTE,
                                                   self.feedback[a].counts() - self._count_zero[a])
               for a in "XYZ" if self._pdo_valid(a, 0x1800)},
        }
        spec = self.codec.specs["PENDANT"]
        if spec.schedule.due(self.syncs - 1):
            p = self.pendant
            frames["PENDANT"] = Pendant(int(p.deadman), int(p.mode), int(p.float_on), int(p.fault_reset),
                                        int(p.stop), p.target_x_m, p.target_y_m, p.target_length_m)
        self._analogue_faults(frames)
        frames.update(self._canopen_frames())
        stuck_now = {f.source for f in self._active("stuck")}
        for name in list(self._stuck):
            if name not in stuck_now:
                del self._stuck[name]
        for name in stuck_now:
            if name in frames:
                frames[name] = self._stuck.setdefault(name, frames[name])
        return frames

    def _analogue_faults(self, frames: dict[str, object]) -> None:
        """Offset steps, noise bursts and rails on a source's analogue value, kept
        inside the DBC's range of that signal."""
        for f in self.sc.faults:
            if f.kind not in ("offset", "noise", "rail") or not f.active(self.t_s) or f.source not in frames:
                continue
            name = ANALOGUE[f.source]
            sig = self.codec.specs[f.source].message.get_signal_by_name(name)
            value = getattr(frames[f.source], name)
            # a drive's position is in its counts, the fault's figures in metres
            per = 1.0 / self.count_m[f.source[6]] if f.source.startswith("DRIVE_") else 1.0
            if f.kind == "offset":
                value += f.offset * per
            elif f.kind == "noise":
                value += self.rng.gauss(0.0, f.noise) * per
            else:
                value = sig.maximum
            if per != 1.0:
                value = round(value)
            frames[f.source] = dataclasses.replace(frames[f.source], **{name: min(max(value, sig.minimum),
                                                                               sig.maximum)})

    def period(self) -> list[can.Message]:
        """Lockstep: on a SYNC, advance one period, then every node's answer."""
        self.advance()
        return self.answer_sync()

    def answer_sync(self, sync_counter: int | None = None) -> list[can.Message]:
        """Every node's frames for the current state (after the frame faults).

        The drives sample their encoders at SYNC, on the SYNCs' own grid: a CiA 402
        drive in a cyclic synchronous mode locks its servo cycle to SYNC, so the k-th
        SYNC's position is the axis's k periods after the first (``sync_counter``, the
        SYNC's CiA 301 counter, counts the periods the firmware skipped too). In real
        time this process's physics runs on its own clock and falls behind at times,
        then answers SYNCs in bursts: the position is carried to the grid with the
        axis's speed (sampled at the physics' last period instead, two SYNCs answered
        back to back read as a velocity of zero, then twice the real one)."""
        if sync_counter is None or self._sync_grid is None:
            ahead = 0.0
            if sync_counter is not None:
                self._sync_grid = (self.t_s, sync_counter, 0)
        else:
            t0, last, periods = self._sync_grid
            periods += (sync_counter - last) % 240 or 1
            ahead = t0 + periods * PERIOD_S - self.t_s
            if abs(ahead) > 10 * PERIOD_S:  # the physics gave up catching up: the grid anew
                t0, periods, ahead = self.t_s, 0, 0.0
            self._sync_grid = (t0, sync_counter, periods)
        s = self.plant.s
        self.feedback["X"].latch(s.cx + s.vcx * ahead)
        self.feedback["Y"].latch(s.cy + s.vcy * ahead)
        self.feedback["Z"].latch(s.length_m - self.sc.payload.cm_offset_m + s.length_rate_mps * ahead)
        self.syncs += 1
        self._apply_pendant_events()
        out = []
        for name, frame in self._frame_contents().items():
            msg = self.packer.pack(name, self.saturated(name, frame))
            msg = self._frame_faults(name, msg)
            if msg is not None:
                out.append(msg)
        while self._delayed and self._delayed[0][0] <= self.cycle:
            out.append(self._delayed.popleft()[1])
        for f in self._active("forge"):
            # a forger on the bus: the firmware's own command frame, well formed
            msg = self.packer.pack(f"DRIVE_{f.source}_CMD", DrivePdoCommand(
                int(CW_ENABLE_OPERATION), round(f.offset / self.count_m[f.source])))
            self.on_frame(msg)
            out.append(msg)
        self.frames_sent += len(out)
        return out

    def saturated(self, name: str, frame):
        """The frame with every value inside its DBC signal's range: a node's ADC, counter
        or converter saturates at its rail (what it can put on the wire), it does not fail."""
        changes = {f: min(max(v, lo), hi) for f, lo, hi in self._rails[name]
                   if not lo <= (v := getattr(frame, f)) <= hi}
        return dataclasses.replace(frame, **changes) if changes else frame

    def _frame_faults(self, name: str, msg: can.Message) -> can.Message | None:
        for f in self.sc.faults:
            if f.source != name or not f.active(self.t_s):
                continue
            if f.kind == "drop":
                self.frames_dropped += 1
                return None
            if f.kind == "delay":
                self._delayed.append((self.cycle + f.delay_cycles, msg))
                return None
            if f.kind == "repeat" and name in self._last_sent:
                return self._last_sent[name]  # the same bytes again: same counter
            if f.kind == "old" and len(self._history[name]) > f.delay_cycles:
                # after this period's frame, one from delay_cycles ago (its counter that far behind)
                self._delayed.append((self.cycle, self._history[name][-f.delay_cycles]))
            if f.kind == "corrupt":
                data = bytearray(msg.data)
                data[-1] ^= 0x01  # one bit flipped in the payload, CRC left as it was
                msg = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)
        self._last_sent[name] = msg
        self._history[name].append(msg)
        return msg

    # -- the truth -------------------------------------------------------------------------
    def truth(self) -> dict[str, float]:
        p, s, acc = self.plant, self.plant.s, self.plant.acc
        th1, th2 = p.angles()
        ex, ey, ez = p.unit_vector()
        fx, fy, fz = self.operator_force
        return {
            "t_s": self.t_s, "cycle": self.cycle, "x_m": s.cx, "y_m": s.cy, "vx_mps": s.vcx,
            "vy_mps": s.vcy, "ax_mps2": acc.acx, "ay_mps2": acc.acy, "px_m": s.px, "py_m": s.py,
            "pz_m": s.pz, "vpx_mps": s.vpx, "vpy_mps": s.vpy, "vpz_mps": s.vpz,
            "length_m": s.length_m, "length_rate_mps": s.length_rate_mps, "length_accel_mps2": p.length_accel,
            "accel_distance_m": self.sensors.accel_distance_m(),
            "theta1_rad": th1, "theta2_rad": th2, "tension_N": acc.tension_N, "taut": int(s.taut),
            "mass_kg": p.m, "force_x_N": fx, "force_y_N": fy, "force_z_N": fz,
            # operator force along the cable, positive lifting (SPEC f_H)
            "f_h_N": -(ex * fx + ey * fy + ez * fz),
            "accel_bias_mps2": self.sensors.bias,
            "cmd_x_mps": self.drives["X"].target_mps, "cmd_y_mps": self.drives["Y"].target_mps,
            "cmd_z_mps": self.drives["Z"].target_mps,
            "drive_x": self.drives["X"].state.value, "drive_y": self.drives["Y"].state.value,
            "drive_z": self.drives["Z"].state.value,
        }
