"""The firmware's 500 Hz cycle as pure code: ``step(state, inputs, config)``.

No I/O: inputs are the decoded, checked frames of one SYNC period; outputs are
the drive commands actually sent (after every limit), the status frame's
content and the internal signals worth plotting. The live loop, the lockstep
bench and the replay tool all call this same function. ``step`` advances the
state it is given in place (the filters are stateful objects) and returns it;
nothing else is kept anywhere, so a cycle is a deterministic function of the
state, the inputs and the configuration.
"""
from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass, field

from drivers.frames import (CW_ENABLE_OPERATION, CW_FAULT_RESET, CW_SHUTDOWN, CW_SWITCH_ON,
                            Accelerometer, CableAngle, DriveCommand, DriveStatus, FirmwareMode,
                            FirmwareStatus, LoadCell, ModeRequest, Pendant, StatusWord, WinchSensor)

from .config import Config
from .control.gains import Gains, autonomous_gains, baseline_gain, cooperation_gains
from .control.horizontal import AUTONOMOUS, COOPERATION, AxisController
from .control.limits import AxisLimits, ramp_to_zero
from .control.vertical import FloatAdmittance
from .estimation.cable_angle import (DEG, AngleKalman, DisagreementMonitor, EncoderHoming,
                                     MagnitudeRateLimiter, beta1, beta1_rate, deadband, hall_angle)
from .estimation.motion import AccelerationFusion, CableLength
from .estimation.vertical import (MassEstimator, axial_terms, operator_force,
                                  payload_acceleration)
from .safety import (ACTIVE_MODES, INHIBIT_LIFT, NO_FAULT, STOPPING, TIMEOUT_FAULTS, F,
                     LeakyBucket, describe, latch)

_DRIVE_FAULT_BIT = int(StatusWord.FAULT)
_OPERATION_ENABLED_BIT = int(StatusWord.OPERATION_ENABLED)

SOURCES = ("CABLE_ANGLE", "WINCH_SENSOR", "LOAD_CELL", "ACCELEROMETER",
           "DRIVE_X_STATUS", "DRIVE_Y_STATUS", "DRIVE_Z_STATUS", "PENDANT")


def source_timeouts(config: Config) -> dict[str, int]:
    """Receive timeout of every source the firmware listens to, in cycles."""
    t = {name: config.safety.sensor_timeout_cycles for name in SOURCES}
    t["PENDANT"] = config.safety.pendant_timeout_cycles
    return t


@dataclass(frozen=True, slots=True)
class CycleInputs:
    """What one SYNC period brought. A frame is None when its source is not valid."""

    cycle: int
    cable_angle: CableAngle | None = None
    winch: WinchSensor | None = None
    load_cell: LoadCell | None = None
    accelerometer: Accelerometer | None = None
    drive_x: DriveStatus | None = None
    drive_y: DriveStatus | None = None
    drive_z: DriveStatus | None = None
    pendant: Pendant | None = None
    #: names of the sources that sent a new good frame this period
    fresh: frozenset[str] = frozenset()
    #: sources with a counter or CRC error this period
    e2e_errors: int = 0
    #: consecutive loop overruns up to this cycle (from the scheduler)
    overruns_in_row: int = 0
    #: the service is shutting down (SIGTERM): controlled stop, then drives disabled
    shutdown: bool = False


def inputs_from_receiver(receiver, cycle: int, overruns_in_row: int = 0,
                         shutdown: bool = False) -> CycleInputs:
    """Collect one period's inputs from a drivers.receiver.Receiver (no I/O)."""
    m = receiver.monitors
    get = lambda n: m[n].latest if m[n].valid else None  # noqa: E731
    return CycleInputs(
        cycle=cycle, cable_angle=get("CABLE_ANGLE"), winch=get("WINCH_SENSOR"),
        load_cell=get("LOAD_CELL"), accelerometer=get("ACCELEROMETER"),
        drive_x=get("DRIVE_X_STATUS"), drive_y=get("DRIVE_Y_STATUS"), drive_z=get("DRIVE_Z_STATUS"),
        pendant=get("PENDANT"),
        fresh=frozenset(n for n in SOURCES if m[n].fresh),
        e2e_errors=sum(1 for n in SOURCES if m[n].error_this_cycle),
        overruns_in_row=overruns_in_row, shutdown=shutdown)


@dataclass(slots=True)
class CycleOutputs:
    commands: tuple[DriveCommand, DriveCommand, DriveCommand]  # X, Y, Z
    status: FirmwareStatus
    signals: dict[str, float]
    #: what happened this cycle, for the log: mode transitions, faults raised or reset
    events: tuple[str, ...] = ()


@dataclass
class FirmwareState:
    """Everything the cycle remembers from one period to the next."""

    config: Config
    mode: FirmwareMode = FirmwareMode.STARTUP
    stop_target: FirmwareMode = FirmwareMode.IDLE
    faults: int = NO_FAULT  # latched, bits of safety.Fault
    cycles_in_mode: int = 0
    float_active: bool = False
    previous_reset: bool = False
    previous_request: int = 0
    was_valid: set[str] = field(default_factory=set)
    # estimators and controllers, built by initial_state
    homing: list = field(default_factory=list)
    angle_kf: list = field(default_factory=list)
    angle_monitor: list = field(default_factory=list)
    rate_limiter: list = field(default_factory=list)
    angle_zero: list = field(default_factory=lambda: [None, None])  # learned in the deadband
    length: CableLength | None = None
    length_monitor: DisagreementMonitor | None = None
    cart_accel: list = field(default_factory=list)
    winch_accel: AccelerationFusion | None = None
    axes: list = field(default_factory=list)
    float_ctl: FloatAdmittance | None = None
    mass: MassEstimator | None = None
    e2e_bucket: LeakyBucket | None = None
    commanded: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    drive_off_cycles: list = field(default_factory=lambda: [0, 0, 0])
    commanded_accel: list = field(default_factory=lambda: [0.0, 0.0, 0.0])


def initial_state(config: Config) -> FirmwareState:
    dt = config.cycle.period_s
    a, k, lim, g = config.angle_sensor, config.kalman, config.limits, config.geometry
    homing_cycles = max(1, round(a.homing_time_s / dt))
    s = FirmwareState(config=config)
    s.homing = [EncoderHoming(homing_cycles, a.homing_max_motion_deg * DEG) for _ in range(2)]
    s.angle_kf = [AngleKalman(k.model, dt, k.encoder_noise_deg * DEG, k.hall_noise_deg * DEG,
                              k.pendulum_accel_noise_radps2, k.kinematic_jerk_noise_radps3, 1.25)
                  for _ in range(2)]
    s.angle_monitor = [DisagreementMonitor(a.disagreement_limit_deg * DEG,
                                           round(a.disagreement_time_s / dt)) for _ in range(2)]
    p = config.angle_processing
    s.rate_limiter = [MagnitudeRateLimiter(p.rate_rise_degps * DEG, p.rate_fall_degps * DEG)
                      for _ in range(2)]
    s.length = CableLength(dt, homing_cycles, g.payload_cm_offset_m)
    s.length_monitor = DisagreementMonitor(config.winch.disagreement_limit_m,
                                           round(config.winch.disagreement_time_s / dt))
    s.cart_accel = [AccelerationFusion(config.cart.accel_blend_hz, dt) for _ in range(2)]
    s.winch_accel = AccelerationFusion(config.winch.accel_blend_hz, dt)
    h = config.horizontal
    s.axes = [AxisController(AxisLimits(lim.velocity_max_mps, lim.acceleration_max_mps2,
                                        lim.wall_margin_m, span - lim.wall_margin_m),
                             dt, h.cart_position_gain_per_s, h.reference_tau_s, h.reference_shaper,
                             g.cable_length_max_m, h.baseline_lowpass_hz)
              for span in (g.workspace_x_m, g.workspace_y_m)]
    f = config.float
    s.float_ctl = FloatAdmittance(f.virtual_mass_kg, f.virtual_damping_Nspm, f.force_deadband_N,
                                  AxisLimits(lim.winch_velocity_max_mps, lim.winch_acceleration_max_mps2,
                                             f.min_length_m, f.max_length_m), dt, f.force_filter_hz)
    s.mass = MassEstimator(config.mass.forgetting_factor, config.mass.initial_variance_kg2)
    s.e2e_bucket = LeakyBucket(config.safety.e2e_error_limit, config.safety.e2e_leak_cycles)
    return s


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


_GETTERS: dict[type, operator.attrgetter] = {}


def _sane(frame) -> bool:
    """Every number of a frame is finite (one sum: finite unless something is not)."""
    getter = _GETTERS.get(type(frame))
    if getter is None:
        names = [f.name for f in dataclasses.fields(frame)]
        assert len(names) >= 2  # attrgetter returns a tuple only for several names
        getter = _GETTERS[type(frame)] = operator.attrgetter(*names)
    return math.isfinite(sum(getter(frame)))


_INPUT_FIELDS = (("cable_angle", "CABLE_ANGLE"), ("winch", "WINCH_SENSOR"), ("load_cell", "LOAD_CELL"),
                 ("accelerometer", "ACCELEROMETER"), ("drive_x", "DRIVE_X_STATUS"),
                 ("drive_y", "DRIVE_Y_STATUS"), ("drive_z", "DRIVE_Z_STATUS"), ("pendant", "PENDANT"))


def _sanitise(inp: CycleInputs) -> tuple[CycleInputs, bool]:
    """Drop any frame carrying a non-finite number; True if one was dropped.

    The drivers never deliver one (their ranges are finite), but the cycle does
    not rely on its callers for that: a NaN must never reach a filter or a command.
    """
    bad = [(attr, name) for attr, name in _INPUT_FIELDS
           if (frame := getattr(inp, attr)) is not None and not _sane(frame)]
    if not bad:
        return inp, False
    return dataclasses.replace(inp, **{attr: None for attr, _ in bad},
                               fresh=inp.fresh - {name for _, name in bad}), True


def _processed_angle(s: FirmwareState, axis: int, theta: float, dt: float) -> float:
    """The angle the horizontal controller sees.

    eq. 1 and Fig. 3: deadband, then the magnitude rate limiter, robust to an
    angle offset and to small fast cable vibration. A plain deadband leaves
    sway smaller than itself undamped (the pendulum has almost no damping of
    its own), so inside the deadband the angle is used high-passed instead: the
    controller works on the angle less a zero that follows it slowly while it
    is inside the deadband and holds while the operator pushes past it. Sway is
    damped to the end, a constant offset is learned instead of making the cart
    creep, and the end of a push does not leave a step behind (which made the
    cart creep back after a release). The result goes through the rate limiter, which passes
    the pendulum's slow swing and stops the fast vibration.
    """
    p = s.config.angle_processing
    width = p.deadband_deg * DEG
    if not p.sway_path:
        return s.rate_limiter[axis].step(deadband(theta, width), dt)
    # the zero the controller trusts: it follows the angle slowly while the angle is
    # inside the deadband and holds while the operator pushes past it
    zero = s.angle_zero[axis]
    if zero is None:  # first angle after homing: an offset is not a step
        zero = min(max(theta, -width), width)
    if abs(theta) <= width:
        tau = 1.0 / (2 * math.pi * p.sway_highpass_hz)
        zero += (theta - zero) * dt / (tau + dt)
    s.angle_zero[axis] = zero
    return s.rate_limiter[axis].step(theta - zero, dt)


def _pendant_request(s: FirmwareState, pendant: Pendant | None) -> tuple[bool, int, bool, bool, bool]:
    """(dead-man, mode request edge, float request, reset edge, stop) from the pendant frame only."""
    if pendant is None:
        s.previous_request = ModeRequest.NONE
        return False, ModeRequest.NONE, False, False, False
    reset = bool(pendant.fault_reset) and not s.previous_reset
    s.previous_reset = bool(pendant.fault_reset)
    deadman = bool(pendant.deadman)
    # a mode request acts on its press, not while held: after a stop or a reset the
    # crane never resumes by itself
    request = pendant.mode_request if pendant.mode_request != s.previous_request else ModeRequest.NONE
    s.previous_request = pendant.mode_request
    return (deadman, request if deadman else ModeRequest.NONE,
            bool(pendant.float_request) and deadman, reset, bool(pendant.stop_request))


def step(s: FirmwareState, inp: CycleInputs, config: Config | None = None) -> tuple[FirmwareState, CycleOutputs]:
    """One cycle: estimation, safety, modes, control, limits. See the module docstring."""
    cfg = config or s.config
    dt = cfg.cycle.period_s
    g, a_cfg, saf = cfg.geometry, cfg.angle_sensor, cfg.safety
    inp, insane = _sanitise(inp)
    active = F.IMPLAUSIBLE_VALUE if insane else NO_FAULT
    sig: dict[str, float] = {}

    # --- cable length and cart motion --------------------------------------------------
    winch, dz = inp.winch, inp.drive_z
    if winch is not None and "WINCH_SENSOR" in inp.fresh:
        s.length.step(winch.cable_enc_m, winch.cable_hall_m)
        if s.length.homed and s.length_monitor.step(s.length.length_m, winch.cable_hall_m):
            active |= F.WINCH_DISAGREEMENT
    length_ok = s.length.homed and _finite(s.length.length_m)
    L_c = s.length.length_m if length_ok else 1.25
    L_p = L_c + g.payload_cm_offset_m
    if length_ok and not g.cable_length_min_m <= L_c <= g.cable_length_max_m:
        active |= F.IMPLAUSIBLE_VALUE
    L_ctl = min(max(L_p, g.cable_length_min_m), g.cable_length_max_m)
    drives = (inp.drive_x, inp.drive_y)
    cart_acc = [s.cart_accel[i].step(d.velocity_mps if d else None, s.commanded_accel[i])
                for i, d in enumerate(drives)]
    winch_acc = s.winch_accel.step(dz.velocity_mps if dz else None, s.commanded_accel[2])

    # --- cable angle -------------------------------------------------------------------
    ca = inp.cable_angle
    thetas, rates, disagree = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    angle_ready = all(h.done for h in s.homing)
    fresh_angle = ca is not None and "CABLE_ANGLE" in inp.fresh
    for i in range(2):
        enc = hall = None
        if fresh_angle:
            raw_enc = ca.theta1_enc_rad if i == 0 else ca.theta2_enc_rad
            raw_hall = ca.theta1_hall_rad if i == 0 else ca.theta2_hall_rad
            hall = hall_angle(raw_hall, a_cfg.hall1_offset_rad if i == 0 else a_cfg.hall2_offset_rad,
                              a_cfg.hall1_gain if i == 0 else a_cfg.hall2_gain)
            homing = s.homing[i]
            if not homing.done:
                homing.add(raw_enc, hall)
                if homing.done:
                    s.angle_kf[i].initialise(raw_enc + homing.zero_rad)
            if homing.done:
                enc = raw_enc + homing.zero_rad
                disagree[i] = enc - hall
                if s.angle_monitor[i].step(enc, hall):
                    active |= F.ENCODER_HALL_DISAGREEMENT
        if s.homing[i].done:
            kf = s.angle_kf[i]
            kf.step(enc, hall, cart_acc[i], L_ctl)
            thetas[i], rates[i] = kf.angle_rad, kf.rate_radps
    if angle_ready and max(abs(thetas[0]), abs(thetas[1])) > a_cfg.angle_limit_deg * DEG:
        active |= F.CABLE_ANGLE_LIMIT
    beta = beta1(thetas[0], thetas[1])
    beta_dot = beta1_rate(thetas[0], thetas[1], rates[0], rates[1])

    # --- payload acceleration, operator force, mass ------------------------------------
    v = cfg.vertical
    terms = axial_terms(thetas[0], beta, rates[0], beta_dot, winch_acc, cart_acc[0], cart_acc[1],
                        g.accel_distance_m)
    acc = inp.accelerometer
    a_meas = acc.accel_z_mps2 if acc is not None else terms.e1_length + terms.e2_centripetal \
        + terms.e3_gravity + terms.e4_cart
    sigmas = (v.sigma_e1_mps2, v.sigma_e2_mps2, v.sigma_e3_mps2, v.sigma_e4_mps2, v.sigma_e5_mps2)
    a_est = {m: payload_acceleration(m, terms, a_meas, g.accel_distance_m, L_p, sigmas)
             for m in ("accelerometer", "individual", "fusion")}
    a_p = a_est[v.method]
    lc = inp.load_cell
    tension = lc.tension_N if lc is not None else math.nan
    m_cfg = cfg.mass
    mass_cycles_needed = round(m_cfg.settle_time_s / dt)
    if lc is not None and not s.float_active and tension > saf.slack_tension_N and length_ok \
            and _finite(a_p) and a_p < -1.0:
        s.mass.update(tension, a_p)
    mass_valid = s.mass.updates >= mass_cycles_needed
    mass = s.mass.mass_kg
    # no force estimate before there is a mass to subtract
    f_h = operator_force(tension, mass, a_p) if lc is not None and s.mass.updates else 0.0
    loaded = mass_valid and mass > m_cfg.unloaded_kg
    if loaded and lc is not None and tension < saf.slack_tension_N:
        active |= F.SLACK_CABLE
    if mass_valid and mass > m_cfg.rating_kg * (1 + m_cfg.overload_margin):
        active |= F.OVERLOAD
    if not _finite(*thetas, *rates, a_p, *cart_acc, winch_acc) or (lc is not None and not _finite(f_h)):
        active |= F.IMPLAUSIBLE_VALUE

    # --- supervision ----------------------------------------------------------------------
    frames = {"CABLE_ANGLE": ca, "WINCH_SENSOR": winch, "LOAD_CELL": lc, "ACCELEROMETER": acc,
              "DRIVE_X_STATUS": inp.drive_x, "DRIVE_Y_STATUS": inp.drive_y, "DRIVE_Z_STATUS": dz,
              "PENDANT": inp.pendant}
    startup_grace = s.mode == FirmwareMode.STARTUP and s.cycles_in_mode < round(2.0 / dt)
    for name, frame in frames.items():
        if frame is not None:
            s.was_valid.add(name)
        elif name in s.was_valid or not startup_grace:
            active |= TIMEOUT_FAULTS[name]
    if s.e2e_bucket.step(inp.e2e_errors):
        active |= F.E2E_ERRORS
    enabled_wanted = s.mode in ACTIVE_MODES or s.mode == FirmwareMode.CONTROLLED_STOP
    for i, d in enumerate((inp.drive_x, inp.drive_y, dz)):
        if d is None:
            continue
        if d.status_word & _DRIVE_FAULT_BIT:
            active |= F.DRIVE_FAULT
        # a drive that left operation enabled by itself (its watchdog, a quick stop)
        # while the firmware believes it is moving the crane
        off = enabled_wanted and not d.status_word & _OPERATION_ENABLED_BIT
        s.drive_off_cycles[i] = s.drive_off_cycles[i] + 1 if off else 0
        if s.drive_off_cycles[i] > saf.drive_enable_cycles:
            active |= F.DRIVE_FAULT
    if inp.overruns_in_row >= saf.overrun_limit:
        active |= F.LOOP_OVERRUNS
    for d, span in ((inp.drive_x, g.workspace_x_m), (inp.drive_y, g.workspace_y_m)):
        if d is not None and not -saf.wall_breach_m <= d.position_m <= span + saf.wall_breach_m:
            active |= F.WALL_BREACH
    if s.mode == FirmwareMode.STARTUP and s.cycles_in_mode > round((a_cfg.homing_time_s * 4 + 2.0) / dt) \
            and not (angle_ready and s.length.homed):
        active |= F.HOMING_FAILED
    if s.faults & F.HOMING_FAILED and not (angle_ready and s.length.homed):
        active |= F.HOMING_FAILED  # its cause lasts until homing succeeds

    deadman, request, float_req, reset, stop_req = _pendant_request(s, inp.pendant)
    if inp.shutdown:
        request, float_req, stop_req = ModeRequest.NONE, False, True
    before = s.faults
    s.faults = latch(s.faults, active, reset)
    events = []
    if s.faults & ~before:
        events.append(f"fault: {describe(s.faults & ~before)}")
    if before & ~s.faults:
        events.append(f"reset: {describe(before & ~s.faults)}")
    stopping = bool(s.faults & STOPPING)
    lift_inhibited = bool(s.faults & INHIBIT_LIFT) or not mass_valid

    # --- modes ------------------------------------------------------------------------------
    mode = s.mode
    new = mode
    positions = [d.position_m if d else 0.0 for d in drives]
    speeds = [d.velocity_mps if d else 0.0 for d in drives]
    if mode == FirmwareMode.STARTUP:
        if stopping:
            new = FirmwareMode.FAULT
        elif angle_ready and s.length.homed and all(f is not None for f in frames.values()):
            new = FirmwareMode.IDLE
    elif mode == FirmwareMode.FAULT:
        if not stopping and reset:
            new = FirmwareMode.IDLE
    elif mode == FirmwareMode.IDLE:
        if stopping:
            new = FirmwareMode.FAULT
        elif inp.shutdown:
            pass
        elif request == ModeRequest.COOPERATION:
            new = FirmwareMode.COOPERATION
        elif request == ModeRequest.AUTONOMOUS:
            new = FirmwareMode.AUTONOMOUS
        elif float_req and not lift_inhibited:
            new = FirmwareMode.FLOAT_ONLY
    elif mode in ACTIVE_MODES:
        if stopping or not deadman or stop_req or request == ModeRequest.IDLE:
            new = FirmwareMode.CONTROLLED_STOP
            s.stop_target = FirmwareMode.FAULT if stopping else FirmwareMode.IDLE
        elif request == ModeRequest.COOPERATION:
            new = FirmwareMode.COOPERATION
        elif request == ModeRequest.AUTONOMOUS:
            new = FirmwareMode.AUTONOMOUS
    elif mode == FirmwareMode.CONTROLLED_STOP:
        if stopping:
            s.stop_target = FirmwareMode.FAULT
        at_rest = all(c == 0.0 for c in s.commanded) and all(abs(x) < saf.standstill_mps for x in
                                                             speeds + [dz.velocity_mps if dz else 0.0])
        if at_rest or s.cycles_in_mode > round(saf.stop_timeout_s / dt):
            new = s.stop_target
    if new != mode:
        events.append(f"mode: {mode.name} -> {new.name}")
        if new in ACTIVE_MODES and mode not in ACTIVE_MODES:
            for i, ax in enumerate(s.axes):
                ax.reset(positions[i], speeds[i])
        s.mode, s.cycles_in_mode = new, 0
    else:
        s.cycles_in_mode += 1
    mode = s.mode

    # --- horizontal control ---------------------------------------------------------------
    h = cfg.horizontal
    L_gains = L_ctl * h.gain_length_factor
    gains_c = cooperation_gains(L_gains, h.zeta, h.cooperation_omega_ratio, h.cooperation_angle_rate_gain)
    gains_a = autonomous_gains(L_gains, h.zeta, h.autonomous_omega_ratio)
    if not h.autonomous_angle_feedback:
        gains_a = Gains(gains_a.k_x, gains_a.k_v, 0.0, 0.0)
    theta_ctl = [0.0, 0.0]
    for i in range(2):
        theta_ctl[i] = _processed_angle(s, i, thetas[i], dt) if angle_ready else 0.0
    targets = ((inp.pendant.target_x_m, inp.pendant.target_y_m) if inp.pendant else positions)
    cmd = [0.0, 0.0, 0.0]
    for i, ax in enumerate(s.axes):
        if mode in (FirmwareMode.COOPERATION, FirmwareMode.AUTONOMOUS) and drives[i] is not None:
            if mode == FirmwareMode.COOPERATION and h.controller == "fixed_gain":
                cmd[i] = ax.step_fixed_gain(baseline_gain(h.baseline_tuned_length_m, h.baseline_zeta),
                                            thetas[i], positions[i])
            else:
                law = AUTONOMOUS if mode == FirmwareMode.AUTONOMOUS else COOPERATION
                intent = h.assist_gain_mps_per_rad * deadband(thetas[i], cfg.angle_processing.deadband_deg * DEG)
                cmd[i] = ax.step(law, gains_c, gains_a, theta_ctl[i], rates[i], positions[i],
                                 speeds[i], targets[i], L_ctl, intent)
        elif mode == FirmwareMode.CONTROLLED_STOP or (mode in ACTIVE_MODES and drives[i] is None):
            cmd[i] = ramp_to_zero(s.commanded[i], saf.stop_deceleration_mps2, dt)
            ax.hold(positions[i], cmd[i])
        else:
            ax.hold(positions[i], 0.0)

    # --- vertical: float mode ---------------------------------------------------------------
    s_float = (mode in ACTIVE_MODES and float_req and mass_valid and lc is not None and length_ok)
    if s_float and not s.float_active:
        s.float_ctl.reset(s.commanded[2])
    s.float_active = s_float
    if s_float:
        cmd[2] = s.float_ctl.step(f_h, L_c)
        if lift_inhibited and cmd[2] < 0.0:
            cmd[2] = max(cmd[2], ramp_to_zero(s.commanded[2], saf.stop_deceleration_mps2, dt), 0.0)
            s.float_ctl.reset(cmd[2])
    elif mode in ACTIVE_MODES or mode == FirmwareMode.CONTROLLED_STOP:
        cmd[2] = ramp_to_zero(s.commanded[2], saf.stop_deceleration_mps2, dt)
        s.float_ctl.reset(cmd[2])
    else:
        s.float_ctl.reset(0.0)

    # --- last line of defence: nothing non-finite or beyond a limit leaves ---------------
    lim = cfg.limits
    v_caps = (lim.velocity_max_mps, lim.velocity_max_mps, lim.winch_velocity_max_mps)
    for i in range(3):
        if not math.isfinite(cmd[i]):
            cmd[i] = 0.0
            s.faults |= F.IMPLAUSIBLE_VALUE
        cmd[i] = min(max(cmd[i], -v_caps[i]), v_caps[i])
    for i in range(3):
        s.commanded_accel[i] = (cmd[i] - s.commanded[i]) / dt
        s.commanded[i] = cmd[i]

    if mode in ACTIVE_MODES or mode == FirmwareMode.CONTROLLED_STOP:
        word = CW_ENABLE_OPERATION
    elif mode == FirmwareMode.IDLE and not inp.shutdown:
        word = CW_SWITCH_ON
    else:
        word = CW_FAULT_RESET if reset else CW_SHUTDOWN
    commands = tuple(DriveCommand(int(word), c) for c in cmd)
    status = FirmwareStatus(
        mode=int(mode), float_active=int(s.float_active), unloaded=int(mass_valid and not loaded),
        lift_inhibited=int(lift_inhibited), deadman_active=int(deadman), fault_bits=int(s.faults),
        mass_est_kg=min(max(mass, 0.0), 655.35) if math.isfinite(mass) else 0.0,
        cable_length_m=min(max(L_p, 0.0), 5.1))

    sig.update(
        theta1_rad=thetas[0], theta2_rad=thetas[1], theta1_dot_radps=rates[0], theta2_dot_radps=rates[1],
        theta1_ctl_rad=theta_ctl[0], theta2_ctl_rad=theta_ctl[1], beta1_rad=beta,
        nis1=s.angle_kf[0].nis, nis2=s.angle_kf[1].nis, enc_hall1_rad=disagree[0],
        enc_hall2_rad=disagree[1], cable_length_m=L_c, payload_length_m=L_p,
        k_v=gains_c.k_v, k_theta=gains_c.k_theta, k_x_auto=gains_a.k_x, k_theta_p_auto=gains_a.k_theta_p,
        cart_ax_mps2=cart_acc[0], cart_ay_mps2=cart_acc[1], winch_acc_mps2=winch_acc,
        a_accelerometer_mps2=a_est["accelerometer"], a_individual_mps2=a_est["individual"],
        a_fusion_mps2=a_est["fusion"], a_payload_mps2=a_p, tension_N=tension,
        operator_force_N=f_h, mass_kg=mass, mode=float(int(mode)), faults=float(int(s.faults)),
        ref_x_m=s.axes[0].reference_m, ref_y_m=s.axes[1].reference_m,
        v_cmd_x_mps=cmd[0], v_cmd_y_mps=cmd[1], v_cmd_z_mps=cmd[2])
    return s, CycleOutputs(commands, status, sig, tuple(events))
