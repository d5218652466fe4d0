"""One object per axis: everything the firmware keeps for it from one period to the next.

A horizontal axis (X, the bridge, sees the cable angle theta1 in the XZ plane;
Y, the trolley, sees theta2 in the YZ plane) owns its encoder homing, its
Kalman filter, its encoder/Hall monitor, the processing of its angle for the
controller, its cart acceleration fusion, its controller, and what was last
commanded. The winch (Z) owns the cable length, its monitor, its acceleration
fusion and the float admittance. Built once from the configuration by
``cycle.initial_state``.
"""
from __future__ import annotations

import math

from drivers.dbc import PERIOD_S
from drivers.frames import CableAngle

from .config import Config, HallCalibration
from .control.cooperation import CooperationAdmittance
from .control.horizontal import AxisController
from .control.limits import AxisLimits
from .control.vertical import FloatAdmittance, WinchMove
from .estimation.cable_angle import ControlAngle, DisagreementMonitor, EncoderHoming, SwingAmplitude, angle_filter, hall_angle
from .estimation.intent import IntentObserver, PayloadTrack
from .estimation.motion import AccelerationFusion, CableLength
from .units import DEG


def nominal_length_m(config: Config) -> float:
    """The cable length assumed until the winch has homed it: the middle of the
    vertical range, where the crane works."""
    return 0.5 * (config.float.min_length_m + config.float.max_length_m)


def homing_cycles(config: Config) -> int:
    return max(1, round(config.angle_sensor.homing_time_s / PERIOD_S))


#: the swing's amplitude is of the angle low-passed at this corner (two sections; Hz): about the
#: pendulum's 0.3-0.6 Hz (its gain there divided out), well below the cable's vibration
SWING_CORNER_HZ = 1.0


class CartAxis:
    """A horizontal axis: its cable angle, its cart, its controller."""

    def __init__(self, name: str, angle: str, config: Config, calibration: HallCalibration, workspace_m: float):
        dt = PERIOD_S
        a, k, p, h, lim = (config.angle_sensor, config.kalman, config.angle_processing, config.horizontal,
                           config.limits)
        self.name = name  # "X" or "Y"; ``angle``: the cable angle it sees, "theta1" or "theta2"
        self.encoder_field, self.hall_field = f"{angle}_enc_rad", f"{angle}_hall_rad"
        self.drive_field = f"drive_{name.lower()}"  # its drive's CycleInputs field
        self.calibration = calibration
        self.homing = EncoderHoming(homing_cycles(config), a.homing_max_motion_deg * DEG)
        self._zero_alpha = PERIOD_S / a.zero_track_time_s if a.zero_track_time_s > 0.0 else 0.0
        self.kalman = angle_filter(k.model, dt, k.encoder_noise_deg * DEG, k.hall_noise_deg * DEG,
                                  k.pendulum_accel_noise_radps2, k.kinematic_jerk_noise_radps3,
                                  nominal_length_m(config))
        self.monitor = DisagreementMonitor(a.disagreement_limit_deg * DEG, round(a.disagreement_time_s / dt))
        self.swing = SwingAmplitude(SWING_CORNER_HZ, dt)  # how far the payload swings about the cart
        self.control_angle = ControlAngle(p.deadband_deg * DEG, p.rate_rise_degps * DEG,
                                          p.rate_fall_degps * DEG, p.sway_path, p.sway_highpass_hz, dt)
        self.accel = AccelerationFusion(config.cart.accel_blend_hz, dt)
        c = config.cooperation
        self.wall_hold_m: float | None = None  # let go pushing into a wall: the cart is held here
        self.hold_push = 0  # periods of a clear push while held at a wall
        self.rest_force_mps2 = 0.0  # the force estimate's average at rest, untouched (the lean while it stops)
        self.pinned = 0  # pushed into a wall (+1 upper, -1 lower): the cart does not back away
        self.rest_hold_m: float | None = None  # at rest in cooperation: the cart's position held here
        self.entering = True  # the next period of the law by intent is its first (from another mode)
        self.swing_hold = False  # the hold at wall_hold_m is of a swing cooperation was taken over with
        self.swing_quiet = 0  # periods that swing has stayed below SWING_DONE_M
        self.hold_force_N = 0.0  # his force, averaged, while held at a swing's centre
        #: the autonomous law last ran in a hold at wall_hold_m (on the angle and the observer's rate),
        #: not in its mode (on the control angle and the filter's rate)
        self.held = False
        self.intent = IntentObserver(c.observer_hz, dt, nominal_length_m(config), c.prefilter_hz)
        # the let-go's own, faster observer (None: the one above decides it)
        self.release = (IntentObserver(c.release_observer_hz, dt, nominal_length_m(config), c.release_prefilter_hz)
                        if c.release_observer_hz > 0.0 else None)
        self._force_observers = (self.intent,) if self.release is None else (self.intent, self.release)
        # the payload's own recent motion, where a stop after a let-go starts from
        self.track = PayloadTrack(max(c.release_time_s, 0.1), dt)
        self._lag_alpha = 1.0 - math.exp(-dt / (config.plausibility.drive_lag_s + dt))
        self.accel_seen = 0.0
        self.observer_input = c.observer_input
        self.observer_on_encoder = c.observer_angle == "encoder"
        #: blend: the fused input's share, and its change per period
        self.fused_share, self._share_step = 1.0, (1.0 if c.observer_blend_s <= 0 else dt / c.observer_blend_s)
        self.admittance = CooperationAdmittance(c.damping_Nspm, c.brake_decel_mps2, c.stop_time_ratio,
                                                c.brake_force_N, c.force_deadband_N, dt, c.release_time_s,
                                                c.repush_force_N, c.release_ratio, lim.acceleration_max_mps2)
        self.limits = AxisLimits(lim.velocity_max_mps, lim.acceleration_max_mps2, lim.wall_margin_m,
                                 workspace_m - lim.wall_margin_m, config.safety.stop_deceleration_mps2,
                                 lim.reaction_time_s)
        self.controller = AxisController(
            self.limits,
            dt, h.cart_position_gain_per_s, h.reference_tau_s, h.reference_shaper,
            config.geometry.cable_length_max_m, h.baseline_lowpass_hz)
        self.workspace_m = workspace_m
        self.velocity_max_mps = lim.velocity_max_mps
        self.acceleration_max_mps2 = lim.acceleration_max_mps2
        self.commanded = 0.0        # m/s, the last command sent
        self.commanded_accel = 0.0  # m/s^2, its change over the last period
        self.drive_off_cycles = 0   # cycles its drive was not in operation enabled while it should be

    @property
    def homed(self) -> bool:
        return self.homing.done

    def resume_from(self, sent_mps: float) -> None:
        """After a pause: the drive has held ``sent_mps`` all along, so the next command is
        limited from it (not from the commands of the missed periods, never sent)."""
        self.commanded, self.commanded_accel = sent_mps, 0.0
        self.controller.v_cmd = sent_mps

    def follow(self, sent_mps: float) -> None:
        """The limit phase sent ``sent_mps`` instead of the controller's command."""
        self.controller.v_cmd = sent_mps

    def release_holds(self) -> None:
        """Out of the cooperation law by intent: no wall hold, no pinning, no rest hold."""
        self.wall_hold_m, self.pinned, self.rest_hold_m = None, 0, None
        self.entering, self.swing_hold, self.swing_quiet, self.held = True, False, 0, False
        self.hold_force_N = 0.0

    def rehome(self) -> None:
        """Forget the encoder's zero (after a fault reset): it is homed again from the Hall."""
        self.homing.reset()
        self.monitor.count = 0

    def estimate_angle(self, frame: CableAngle | None, cart_accel_mps2: float, length_m: float,
                       track_zero: bool = True) -> tuple[float, float, float, bool]:
        """One period of the angle: homing, cross-check and the Kalman filter.

        ``frame`` is this period's fresh angle frame, or None. ``track_zero``: the encoder's zero
        follows the Hall (not while a fault is latched: a sensor found wrong is not learned from;
        after the Hall's fault had gone, the zero it had dragged held the reset). Returns (angle rad,
        rate rad/s, encoder less Hall rad, disagreement lasted past its limit)."""
        encoder = hall = None
        disagreement, tripped = 0.0, False
        if frame is not None:
            raw = getattr(frame, self.encoder_field)
            cal = self.calibration
            hall = hall_angle(getattr(frame, self.hall_field), cal.hall_offset_rad, cal.hall_gain)
            homing = self.homing
            if not homing.done:
                homing.add(raw, hall)
                if homing.done:
                    self.kalman.initialise(raw + homing.zero_rad)
                    for obs in self._force_observers:
                        obs.reset(raw + homing.zero_rad, at_rest=True)
            if homing.done:
                encoder = raw + homing.zero_rad
                disagreement = encoder - hall
                tripped = self.monitor.step(encoder, hall)
                homing.track(raw, hall, self._zero_alpha if track_zero else 0.0, self.monitor.limit)
        if not self.homing.done:
            for obs in self._force_observers:
                obs.reset(0.0)
            self.swing.reset()
            return 0.0, 0.0, disagreement, tripped
        kf = self.kalman
        kf.step(encoder, hall, cart_accel_mps2, length_m)
        self.swing.step(kf.angle_rad, length_m)
        self.accel_seen += self._lag_alpha * (self.commanded_accel - self.accel_seen)
        accel = self._observer_accel(cart_accel_mps2)
        # the encoder itself (None without a fresh frame: the observers run on their model), or the filter's angle
        measured = encoder if self.observer_on_encoder else kf.angle_rad
        for obs in self._force_observers:
            obs.step(measured, accel, length_m)
        return kf.angle_rad, kf.rate_radps, disagreement, tripped

    def _observer_accel(self, fused_mps2: float) -> float:
        """The cart acceleration the force observers are fed (``observer_input``): the commanded
        one through the drive's lag, the fused one (the angle filter's input, ``fused_mps2``), or
        (blend) the fused one while the admittance is at rest and the commanded one while it
        moves. On the filter's angle (``observer_angle`` filtered) the commanded input let the
        loop the lean closes ring at rest on light payloads, the fused one did not; in a push and
        its stop the commanded one (what the cart does) leaves the least transient in the
        estimate. At rest both are near 0 (the cart still), so the change-over is seamless; it
        takes ``observer_blend_s`` (a noise kick of the admittance at rest is no change)."""
        if self.observer_input != "blend":
            return self.accel_seen if self.observer_input == "command" else fused_mps2
        adm = self.admittance
        at_rest = adm.velocity_mps == 0.0 and not adm.stopping
        step = self._share_step
        self.fused_share = min(self.fused_share + step, 1.0) if at_rest else max(self.fused_share - step, 0.0)
        return self.fused_share * fused_mps2 + (1.0 - self.fused_share) * self.accel_seen


class WinchAxis:
    """The winch: the cable length, its acceleration, float mode, autonomous moves."""

    name = "Z"
    drive_field = "drive_z"

    def __init__(self, config: Config):
        dt = PERIOD_S
        w, f, lim = config.winch, config.float, config.limits
        self.length = CableLength(dt, homing_cycles(config), config.geometry.payload_cm_offset_m)
        self.monitor = DisagreementMonitor(w.disagreement_limit_m, round(w.disagreement_time_s / dt))
        self.accel = AccelerationFusion(w.accel_blend_hz, dt)
        self.limits = AxisLimits(lim.winch_velocity_max_mps, lim.winch_acceleration_max_mps2, f.min_length_m,
                                 f.max_length_m, config.safety.stop_deceleration_mps2, lim.reaction_time_s)
        self.float_ctl = FloatAdmittance(f.virtual_mass_kg, f.virtual_damping_Nspm, f.force_deadband_N,
                                         self.limits, dt, f.force_filter_hz, f.force_filter_order)
        self.move = WinchMove(self.limits, w.move_speed_mps, w.move_acceleration_mps2, w.move_jerk_mps3,
                              w.move_position_gain_per_s, dt)
        #: the length assumed until the winch has homed it
        self.nominal_length_m = nominal_length_m(config)
        self.velocity_max_mps = lim.winch_velocity_max_mps
        self.acceleration_max_mps2 = lim.winch_acceleration_max_mps2
        self.commanded = 0.0
        self.commanded_accel = 0.0
        self.drive_off_cycles = 0

    @property
    def homed(self) -> bool:
        return self.length.homed

    def resume_from(self, sent_mps: float) -> None:
        """After a pause: as CartAxis.resume_from, for the winch and its float admittance."""
        self.commanded, self.commanded_accel = sent_mps, 0.0
        self.float_ctl.v_cmd = sent_mps

    def rehome(self) -> None:
        """Forget the drum encoder's reference (after a fault reset)."""
        self.length.reset()
        self.monitor.count = 0

    def follow(self, sent_mps: float) -> None:
        """The limit phase sent ``sent_mps`` instead of the float admittance's command."""
        self.float_ctl.v_cmd = sent_mps
        self.float_ctl.v_up = -sent_mps
