"""The simulator core: one period (the DBC's SYNC period) at a time, no I/O.

``on_frame`` takes what arrives from the firmware (the drives' RPDOs, NMT, SDO,
its heartbeat); ``period`` advances the physics by one period and returns the frames
every node answers the SYNC with, after the fault injectors. The loop in ``runner``
puts this on a bus, in lockstep or in real time.

The three drives are CiA 402 slaves on the ``canopen`` library (``canopen_drive``:
a ``LocalNode`` each, from the shipped EDS) on a ``canopen.Network`` of their own
whose bus is this process's (``SimBus``): what the master writes to their PDO
objects is what they send and take, their heartbeats run on the simulator's clock.
"""
from __future__ import annotations

import dataclasses
import math
import random
from collections import defaultdict, deque
from dataclasses import dataclass

import can
import canopen

from drivers import canopen_plan as plan
from drivers.codec import Codec, FrameError, Packer, signal_range
from drivers.dbc import PERIOD_S
from drivers.frames import (
    CW_ENABLE_OPERATION,
    DrivePdoCommand,
    FirmwareMode,
    Heartbeat,
    ModeRequest,
    Pendant,
)
from firmware.units import G

from .canopen_drive import (
    STATE_INITIALISING,
    STATE_OPERATIONAL,
    STATE_PRE_OPERATIONAL,
    STATE_STOPPED,
    CanopenDrive,
    SimBus,
    plan_configuration,
)
from .drives import Feedback, VelocityLoop
from .operator_model import Operator
from .plant import Plant
from .scenario import ANALOGUE, Scenario
from .sensors import COUNT_RAD, LOAD_CELL_RATING_N, Sensors

#: CiA 301 NMT heartbeat states
BOOT_UP, STOPPED, OPERATIONAL, PRE_OPERATIONAL = STATE_INITIALISING, STATE_STOPPED, STATE_OPERATIONAL, \
    STATE_PRE_OPERATIONAL
#: the simulated drives' serial numbers (0x1018:04): this plus the node ID
SERIAL_BASE = 0x51A0_0000
#: our sensor nodes' heartbeats (the drives' are their own, the firmware's is its own)
NODE_HEARTBEATS = ("HB_ANGLE_SENSOR", "HB_WINCH_SENSOR", "HB_LOAD_CELL", "HB_ACCELEROMETER", "HB_PENDANT")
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


def _arbitration(msg: can.Message) -> int:
    return msg.arbitration_id


class _NmtStates:
    """The drives' NMT states by axis (a mapping; setting one takes the drive there)."""

    def __init__(self, nodes: dict[str, CanopenDrive]):
        self._nodes = nodes

    def __getitem__(self, axis: str) -> int:
        return self._nodes[axis].nmt_code

    def __setitem__(self, axis: str, state: int) -> None:
        self._nodes[axis].set_nmt(state)

    def __eq__(self, other) -> bool:
        return dict(self.items()) == dict(other)

    def items(self):
        return ((a, self[a]) for a in self._nodes)

    def __repr__(self) -> str:
        return repr(dict(self.items()))


#: an operator waiting for the ready lamp (``when_ready``) this long presses anyway
WHEN_READY_GIVE_UP_S = 10.0
#: said when the operator has waited for the ready lamp, with how late the script now runs
SCRIPT_LATE = "hil_sim: script late by"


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
        # the drives as CANopen slaves, commissioned with the network plan's values (stored:
        # a reset brings them back, as 0x1010 does on a real drive), powered and started
        # (what the firmware's NMT master does at start-up); position counted from here
        self.t_s = 0.0  # (the drives' clock)
        self.bus = SimBus(self._clock)
        self.network = canopen.Network(self.bus)
        self._count_zero = {a: 0 for a in "XYZ"}  # position counted from here (a reset restarts it)
        consumer_ms = round(d.heartbeat_consumer_s * 1000)
        wd = max(1, round(d.watchdog_s / PERIOD_S))
        self.nodes: dict[str, CanopenDrive] = {}
        for a, n in plan.DRIVE_NODES.items():
            # (its quick stop, 0x6085, in its counts/s^2: the scenario's deceleration until written)
            stored = {**plan_configuration(n, consumer_ms),
                      (plan.QUICK_STOP_DECELERATION, 0): round(d.quick_stop_mps2 / self.count_m[a]),
                      (0x1018, 2): d.product_code}
            modes = (plan.MODE_PROFILE_VELOCITY, plan.MODE_CYCLIC_SYNC_VELOCITY)
            if not d.cyclic_sync_velocity:
                modes = modes[:1]
                stored[(plan.MODES_OF_OPERATION, 0)] = plan.MODE_PROFILE_VELOCITY
            node = CanopenDrive(self.network, n, name=a, serial=SERIAL_BASE + n,
                                accel_max_mps2=d.winch_accel_max_mps2 if a == "Z" else d.accel_max_mps2,
                                quick_stop_mps2=d.quick_stop_mps2, watchdog_cycles=wd,
                                scaling=plan.Scaling(1.0 / self.count_m[a]), clock=self._clock, stored=stored,
                                modes=modes)
            node.on_reset.append(lambda communication_only, a=a: self._restarted(a, communication_only))
            node.power_on()
            node.set_nmt(OPERATIONAL)
            self.nodes[a] = node
        self.bus.take()  # (the power-on's boot-ups: before the firmware was there)
        self._count_zero = {a: 0 for a in "XYZ"}  # (commissioned: its counts are the axis's, from 0)
        #: the drives' device state machines, ramps and watchdogs (``hil_sim.drives.Drive``)
        self.drives = {a: node.drive for a, node in self.nodes.items()}
        #: the drives' object dictionaries (``CanopenDrive.value`` and friends)
        self.sdo = self.nodes
        #: the drives' NMT states, as their heartbeats say them (settable, as a drive that
        #: goes there by itself)
        self.nmt = _NmtStates(self.nodes)
        self._drive_heartbeats = {plan.heartbeat_id(n): a for a, n in plan.DRIVE_NODES.items()}
        self._drive_tpdo1 = {plan.tpdo1_id(n): f"DRIVE_{a}_STATUS" for a, n in plan.DRIVE_NODES.items()}
        self._rebooted: set[int] = set()          # the drive_reboot faults already acted on
        #: (physics time of the first SYNC with a counter, the last counter, periods since)
        self._sync_grid: tuple[float, int, int] | None = None
        self._hb_specs = [(name, self.codec.specs[name]) for name in NODE_HEARTBEATS]
        pd = scenario.pendant
        self.pendant = PendantState(pd.deadman, _MODES[pd.mode], pd.float_on,
                                    target_x_m=g.x_m, target_y_m=g.y_m)
        self._events = sorted(scenario.pendant_events, key=lambda e: e.at_s)
        #: the firmware's mode from its FW_STATUS (None: none seen), for ``when_ready`` events
        self.firmware_mode: int | None = None
        self._status_spec = self.codec.specs["FW_STATUS"]
        self._event_delay_s = 0.0  # how late a when_ready event came: the later events with it
        #: the operator waits for the ready lamp now: the script's clock holds, his hands
        #: are off the load and the injected faults pause (a fault or a push that kept the
        #: firmware from IDLE would hold the script for ever)
        self.script_waiting = False
        self._waited_since: float | None = None
        self.gave_up: list[float] = []  # the when_ready events he pressed without the lamp
        #: what the simulator has to say of its script, for its runner to print (drained)
        self.said: deque[str] = deque(maxlen=16)
        self._next_event = 0
        self.cycle = 0  # physics periods
        self.syncs = 0  # SYNCs answered (the slow frames are scheduled on these)
        self.t_s = 0.0
        self.operator_force = (0.0, 0.0, 0.0)
        self._last_sent: dict[str, can.Message] = {}
        self._sync_data = b""
        self._delayed: deque = deque()
        self._stuck: dict[str, object] = {}
        #: each node's last frames, for the "old" fault (a bounded window)
        self._history: dict[str, deque] = defaultdict(lambda: deque(maxlen=64))
        self._rails = rails(self.codec)
        self.frames_sent = 0
        self.frames_dropped = 0

    # -- input ------------------------------------------------------------------------------
    def on_frame(self, msg: can.Message) -> list[can.Message]:
        """A frame from the firmware, to every node that listens to its identifier (the
        drives' RPDOs, NMT, SDO, the firmware's heartbeat they consume); returns what the
        nodes answer at once (SDO responses, boot-ups), which the bus loop sends. SYNC is
        ``answer_sync``'s."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return []
        if msg.arbitration_id == self._status_spec.frame_id:
            # the pendant's lamps: the firmware's mode, as its FW_STATUS says (a bad frame: unchanged)
            try:
                self.firmware_mode = self.codec.decode(self._status_spec, msg.data)[0].mode
            except FrameError:
                pass
            return []
        self.network.notify(msg.arbitration_id, bytes(msg.data), self.t_s)
        return self.bus.take()

    def _clock(self) -> float:
        return self.t_s

    def _restarted(self, axis: str, communication_only: bool) -> None:
        """A drive's reset: on a reset node its position counter starts again."""
        if not communication_only:
            self._count_zero[axis] = self.feedback[axis].counts()

    def _consumer_cycles(self, axis: str) -> int | None:
        """The drive's consumer time of the firmware's heartbeat (0x1016:01), in periods."""
        value = self.nodes[axis].value(0x1016, 1)
        if (value >> 16) & 0x7F != plan.FIRMWARE_NODE or not value & 0xFFFF:
            return None
        return max(1, round((value & 0xFFFF) / 1000 / PERIOD_S))

    def reboot(self, axis: str) -> None:
        """A drive resets (a brown-out, its own watchdog): its state machine and position
        counter start again, it sends its boot-up and waits pre-operational (no PDOs)
        for the NMT master's start."""
        self.nodes[axis].reboot()

    # -- one period ----------------------------------------------------------------------
    def _apply_pendant_events(self) -> None:
        on = {"on": True, "off": False}
        while (self._next_event < len(self._events)
               and self._events[self._next_event].at_s + self._event_delay_s <= self.t_s + 1e-9):
            e = self._events[self._next_event]
            if e.when_ready:
                ready = self.firmware_mode == FirmwareMode.IDLE
                if not ready:
                    if self._waited_since is None:
                        self._waited_since = self.t_s
                    if self.t_s - self._waited_since >= WHEN_READY_GIVE_UP_S:
                        ready = True  # the lamp never came: he presses anyway, and says so
                        self.gave_up.append(e.at_s)
                        self.said.append(f"hil_sim: the operator gave up waiting for the ready lamp (the "
                                         f"event at {e.at_s:g} s, firmware not IDLE for "
                                         f"{WHEN_READY_GIVE_UP_S:g} s): pressed anyway")
                if not ready or self.script_waiting:
                    # what follows comes as late as this does: a press held for 0.1 s is still
                    # one, and his push 0.4 s after the press still comes after it (an event
                    # due when the firmware is IDLE already is not late: the period's rounding)
                    self._event_delay_s = max(self._event_delay_s, self.t_s - e.at_s)
                if ready and self.script_waiting:  # (benches count their kill times on it)
                    self.said.append(f"{SCRIPT_LATE} {self._event_delay_s:.3f} s")
                self.script_waiting = not ready
                if not ready:
                    break  # the operator waits for the ready lamp: the script's clock holds
                self._waited_since = None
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

    @property
    def script_t_s(self) -> float:
        """The scenario's clock: the physics' time less what the operator waited for the
        ready lamp (``when_ready``). The pendant events, the operator's actions and the
        injected faults are scripted on it, so a start-up slowed by a loaded machine
        delays them all alike: a push scripted 0.4 s after a press stays 0.4 s after it."""
        return self.t_s - self._event_delay_s

    def _scripted(self, f) -> bool:
        """Whether the scripted fault ``f`` acts now (none while the operator waits)."""
        return not self.script_waiting and f.active(self.script_t_s)

    def _active(self, kind: str):
        return [f for f in self.sc.faults if f.kind == kind and self._scripted(f)]

    def advance(self) -> None:
        """Physics and drives over one period."""
        plant, s = self.plant, self.plant.s
        overload = sum(f.extra_mass_kg for f in self._active("overload"))
        plant.m = self.base_mass + overload
        for k, f in enumerate(self.sc.faults):
            if f.kind == "drive_fault":
                self.drives[f.source].injected_fault = self._scripted(f)
            if f.kind == "drive_stall":
                self.drives[f.source].stalled = self._scripted(f)
            if f.kind == "drive_reboot" and self._scripted(f) and k not in self._rebooted:
                self._rebooted.add(k)
                self.reboot(f.source)
        velocities = {"X": s.vcx, "Y": s.vcy, "Z": s.length_rate_mps}
        before = {axis: drive.velocity_reference for axis, drive in self.drives.items()}
        for axis, node in self.nodes.items():  # (its consumer of the firmware's heartbeat too)
            node.period(PERIOD_S, velocities[axis])
        # a drive in cyclic synchronous velocity interpolates its setpoint over the SYNC
        # period (CiA 402's interpolation period, 0x60C2) rather than stepping it
        ramp = {axis: (before[axis], drive.velocity_reference - before[axis])
                for axis, drive in self.drives.items()}
        fop = ((0.0, 0.0, 0.0) if self.script_waiting  # (his hands off while he waits)
               else self.operator.force(self.script_t_s, (s.vpx, s.vpy, s.vpz)))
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

    def _node_heartbeats(self) -> dict[str, object]:
        """Our sensor nodes' heartbeats due at this SYNC (each node's own timer, here on
        the SYNCs)."""
        silent = {f.source for f in self._active("heartbeat_loss")}
        return {name: Heartbeat(OPERATIONAL) for name, spec in self._hb_specs
                if spec.schedule.due(self.syncs - 1) and name not in silent}

    def _drive_frames(self) -> list[tuple[str | None, can.Message]]:
        """The drives' frames of this SYNC: fed the encoders' counts, the SYNC to their
        network (the RPDOs since the last one take effect, the synchronous TPDOs go out),
        whatever else they sent since (EMCY, boot-up), and their heartbeats due. Named
        where the codec knows the identifier, for the frame faults."""
        for axis, node in self.nodes.items():
            fb = self.feedback[axis]
            node.feed_counts(fb.counts() - self._count_zero[axis],
                             round((fb._counts[1] - fb._counts[0]) / PERIOD_S))
        self.network.notify(plan.SYNC_COB_ID, self._sync_data, self.t_s)
        silent = {plan.heartbeat_id(plan.DRIVE_NODES[f.source]) for f in self._active("heartbeat_loss")
                  if f.source in plan.DRIVE_NODES}
        out = []
        for msg in (*self.bus.take(), *self.bus.due(self.t_s, silent)):
            spec = self.codec.by_id.get(msg.arbitration_id)
            out.append((spec.name if spec else None, msg))
        return out

    def _frame_contents(self, drive_frames) -> tuple[dict[str, object], list]:
        """Every node's frame contents for this SYNC, after the sensor faults: our nodes'
        as frame contents; the drives' as the frames they sent, except the TPDO1s a
        content fault (offset, noise, rail, stuck) is on, decoded to be changed."""
        sen = self.sensors
        drift = {f.source: f.drift_per_s * (self.script_t_s - f.start_s) for f in self._active("drift")}
        frames = {
            "CABLE_ANGLE": sen.cable_angle(self.t_s, drift.get("CABLE_ANGLE", 0.0)),
            "WINCH_SENSOR": sen.winch(drift.get("WINCH_SENSOR", 0.0)),
            "LOAD_CELL": sen.load_cell(drift.get("LOAD_CELL", 0.0)),
            "ACCELEROMETER": sen.accelerometer(drift.get("ACCELEROMETER", 0.0), self.t_s),
        }
        spec = self.codec.specs["PENDANT"]
        if spec.schedule.due(self.syncs - 1):
            p = self.pendant
            frames["PENDANT"] = Pendant(int(p.deadman), int(p.mode), int(p.float_on), int(p.fault_reset),
                                        int(p.stop), p.target_x_m, p.target_y_m, p.target_length_m)
        frames.update(self._node_heartbeats())
        touched = {f.source for f in self.sc.faults if f.kind in ("offset", "noise", "rail", "stuck")
                   and self._scripted(f)}
        raw = []
        for name, msg in drive_frames:
            if name in touched and name.endswith("_STATUS"):
                frames[name], _ = self.codec.decode(self.codec.specs[name], msg.data)
            else:
                raw.append((name, msg))
        self._analogue_faults(frames)
        stuck_now = {f.source for f in self._active("stuck")}
        for name in list(self._stuck):
            if name not in stuck_now:
                del self._stuck[name]
        for name in stuck_now:
            if name in frames:
                frames[name] = self._stuck.setdefault(name, frames[name])
        return frames, raw

    def _analogue_faults(self, frames: dict[str, object]) -> None:
        """Offset steps, noise bursts and rails on a source's analogue value, kept
        inside the DBC's range of that signal; counts lost by the theta1 encoder."""
        for f in self.sc.faults:
            if f.kind in ("encoder_counts", "encoder_slip") and "CABLE_ANGLE" in frames and self._scripted(f):
                lost = f.offset if f.kind == "encoder_counts" else f.drift_per_s * (self.script_t_s - f.start_s)
                a = frames["CABLE_ANGLE"]
                frames["CABLE_ANGLE"] = dataclasses.replace(
                    a, theta1_enc_rad=a.theta1_enc_rad + round(lost / COUNT_RAD) * COUNT_RAD)
                continue
            if f.kind not in ("offset", "noise", "rail") or not self._scripted(f) or f.source not in frames:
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
        gap = 1  # periods since the last SYNC (its counter's step)
        if sync_counter is None or self._sync_grid is None:
            ahead = 0.0
            if sync_counter is not None:
                self._sync_grid = (self.t_s, sync_counter, 0)
        else:
            t0, last, periods = self._sync_grid
            gap = (sync_counter - last) % 240 or 1
            periods += gap
            ahead = t0 + periods * PERIOD_S - self.t_s
            if abs(ahead) > 10 * PERIOD_S:  # the physics gave up catching up: the grid anew
                t0, periods, ahead = self.t_s, 0, 0.0
            self._sync_grid = (t0, sync_counter, periods)
        # the drive latches on its own clock, every period, SYNC or not (a drive in a cyclic
        # synchronous mode free-runs when SYNC pauses): after SYNCs the master skipped, what
        # it sends is the latch of one period ago, not the one before the pause (with the
        # latch on SYNC alone, a 30-period stall of the firmware read as 1 mm, then 29 mm in
        # one period: 14 m/s)
        s, latches = self.plant.s, min(gap, len(self.feedback["X"]._counts) - 1)
        for back in range(latches - 1, -1, -1):
            dt = ahead - back * PERIOD_S
            self.feedback["X"].latch(s.cx + s.vcx * dt)
            self.feedback["Y"].latch(s.cy + s.vcy * dt)
            self.feedback["Z"].latch(s.length_m - self.sc.payload.cm_offset_m + s.length_rate_mps * dt)
        self.syncs += 1
        self._apply_pendant_events()
        self._sync_data = b"" if sync_counter is None else bytes([sync_counter])
        contents, raw = self._frame_contents(self._drive_frames())
        out = []
        for name, frame in contents.items():
            msg = self._frame_faults(name, self.packer.pack(name, self.saturated(name, frame)))
            if msg is not None:
                out.append(msg)
        for name, msg in raw:
            msg = self._frame_faults(name, msg) if name is not None else msg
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
        # in the order a CAN bus puts them on the wire: its arbitration, lowest identifier
        # first (EMCY, the drives' TPDO1, the sensors, the pendant, heartbeats last); sent
        # one by one over a software bus, the last comes a few hundred microseconds after
        # the first, so the drives' feedback must not be the last
        out.sort(key=_arbitration)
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
            if f.source != name or not self._scripted(f):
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
            "t_s": self.t_s, "script_t_s": self.script_t_s, "cycle": self.cycle, "x_m": s.cx, "y_m": s.cy, "vx_mps": s.vcx,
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
