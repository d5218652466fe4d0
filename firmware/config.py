"""Firmware configuration: one TOML file, typed sections, validated on load.

Every parameter has its default here and only here, with its unit in its name
and its allowed range beside it. Loading reports every bad field at once, one
line each: the field, the value given and what is allowed. Unknown sections and
keys are errors, so a typo never silently leaves a default in force.
"""
from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from drivers.bus import INTERFACES, BusConfig
from drivers.dbc import PERIOD_S
from drivers.schema import ConfigError, as_dict, build_sections, choice, flag, num, read_toml, table, text, toml_lines
from drivers.tracelog import SUFFIXES as TRACE_SUFFIXES

__all__ = ["Config", "ConfigError", "DEFAULT_PATH", "as_dict", "fingerprint", "from_dict", "load", "upgrade"]

DEFAULT_PATH = Path(__file__).parent / "config" / "default.toml"


@dataclass(frozen=True)
class GeometryConfig:
    accel_distance_m: float = num(0.9, 0.05, 5.0, doc="L_a, pivot to accelerometer")
    payload_cm_offset_m: float = num(0.1, 0.0, 2.0, doc="delta_cm, attachment point to payload centre of mass (eq. 28)")
    workspace_x_m: float = num(3.3, 0.5, 50.0)
    workspace_y_m: float = num(2.15, 0.5, 50.0)
    cable_length_min_m: float = num(0.4, 0.1, 10.0, doc="shortest plausible cable (pivot to attachment)")
    cable_length_max_m: float = num(3.5, 0.2, 20.0, doc="longest plausible cable")


@dataclass(frozen=True)
class HallCalibration:
    """The calibration of one axis's Hall sensor against the nominal transfer."""

    hall_offset_rad: float = num(0.0, -0.2, 0.2, doc="Hall reading at a vertical cable")
    hall_gain: float = num(1.0, 0.5, 1.5, doc="Hall gain against the nominal transfer")


@dataclass(frozen=True)
class AngleSensorConfig:
    homing_time_s: float = num(0.5, 0.02, 10.0, doc="Hall averaging at start-up to zero the encoders")
    homing_max_motion_deg: float = num(2.0, 0.1, 20.0, doc="cable must be this still while homing")
    zero_track_time_s: float = num(10.0, 0.0, 3600.0, doc="after homing the encoders' zero follows the Hall "
                                   "with this time constant: the homing's average carries the Hall noise's "
                                   "error (0.3 mrad on the datasheet's, a force of m g times it the cooperation "
                                   "law follows); 0: the zero stays as homed")
    disagreement_limit_deg: float = num(2.0, 0.2, 20.0, doc="encoder vs Hall")
    disagreement_time_s: float = num(0.2, 0.0, 5.0, doc="how long a disagreement must last to be a fault")
    angle_limit_deg: float = num(30.0, 2.0, 45.0, doc="cable angle beyond which motion stops")
    x: HallCalibration = table(HallCalibration, doc="theta1, the cable in the XZ plane (bridge axis)")
    y: HallCalibration = table(HallCalibration, doc="theta2, the cable in the YZ plane (trolley axis)")


@dataclass(frozen=True)
class KalmanConfig:
    model: str = choice("pendulum", ("pendulum", "kinematic3"),
                        doc="process model: linearised cable driven by cart acceleration, or constant-jerk kinematics")
    encoder_noise_deg: float = num(0.026, 1e-4, 5.0, lo_open=True, doc="0.09 deg quantisation / sqrt(12)")
    hall_noise_deg: float = num(0.3, 1e-3, 10.0, doc="Hall noise, 1 sigma")
    pendulum_accel_noise_radps2: float = num(1.0, 1e-4, 1e3, doc="unmodelled angular acceleration (operator, coupling)")
    kinematic_jerk_noise_radps3: float = num(0.5, 1e-3, 1e5, doc="white jerk of the kinematic model")


@dataclass(frozen=True)
class AngleProcessingConfig:
    deadband_deg: float = num(1.0, 0.0, 10.0, doc="theta_db1 of eq. 1 (paper: 1 deg)")
    rate_rise_degps: float = num(8.0, 0.1, 1e4, doc="rising limit of |theta_p1|: faster than the swing, slower than cable vibration")
    rate_fall_degps: float = num(300.0, 0.1, 1e5, doc="falling limit of |theta_p1|")
    sway_path: bool = flag(True, doc="damp sway smaller than the deadband through a high-passed angle")
    sway_highpass_hz: float = num(0.05, 0.001, 2.0, doc="corner of the sway path's high-pass; an offset decays through it")


@dataclass(frozen=True)
class HorizontalConfig:
    controller: str = choice("adaptive", ("adaptive", "fixed_gain"),
                             doc="adaptive: the paper's gains from the cable length; fixed_gain: velocity proportional to angle")
    zeta: float = num(0.9, 0.05, 2.0, doc="damping of the complex poles")
    cooperation_omega_ratio: float = num(1.5, 1.0, 10.0, lo_open=True, doc="omega_n / sqrt(g/L), above 1 (eq. 21)")
    cooperation_angle_rate_gain: bool = flag(False, doc="use K_theta_p in cooperation, placing p1 = omega_n")
    autonomous_omega_ratio: float = num(1.5, 1.0, 10.0, doc="omega_n / sqrt(g/L); p1 = omega_n (eq. 26)")
    reference_tau_s: float = num(0.8, 0.0, 10.0, doc="first-order low-pass on the autonomous target")
    cart_position_gain_per_s: float = num(4.0, 0.0, 100.0, doc="k_p of v_cmd = v_d + k_p (x_d - x)")
    baseline_tuned_length_m: float = num(2.5, 0.2, 10.0, doc="fixed-gain baseline: length it is tuned for")
    baseline_zeta: float = num(0.7, 0.05, 3.0, doc="fixed-gain baseline: damping at its tuned length")
    baseline_lowpass_hz: float = num(1.5, 0.0, 50.0,
                                     doc="fixed-gain baseline: two-pole low-pass on the angle against "
                                         "cable vibration, as that method needs; 0: none")
    autonomous_angle_feedback: bool = flag(True, doc="autonomous law uses K_theta and K_theta_p; false: "
                                                     "position only (the paper's no-angle-feedback case)")
    reference_shaper: str = choice("none", ("none", "zv", "zvd"),
                                   doc="input shaper on the autonomous reference, timed on the pendulum "
                                       "period of the measured length")
    assist_gain_mps_per_rad: float = num(0.0, 0.0, 100.0,
                                         doc="cooperation: cart speed asked per rad of the deadbanded "
                                             "angle, the operator's intent, on top of the paper's law "
                                             "(which damps the speed towards 0); 0: the paper's law")
    gain_length_factor: float = num(1.0, 0.5, 2.0, doc="gains are computed for this times the measured "
                                                       "length: 1 in service, other values test robustness")


@dataclass(frozen=True)
class CooperationConfig:
    """Cooperation mode: the operator's force estimated from the cable dynamics, followed by an
    admittance, while the state feedback damps the sway he did not cause."""

    law: str = choice("intent", ("intent", "paper"),
                      doc="intent: admittance on the estimated operator force, the sway damped around "
                          "the angle that force holds; paper: the paper's "
                          "two-gain law on the deadbanded angle ([angle_processing], [horizontal] cooperation_*)")
    observer_hz: float = num(1.0, 0.05, 20.0, doc="the force observer's three poles (rad/s / 2 pi): how fast a "
                             "push is seen against how much angle noise reaches the force")
    observer_mass_kg: float = num(45.0, 1.0, 1000.0, doc="observer_hz holds for this payload; a lighter one m gets "
                                  "observer_hz (observer_mass_kg / m)^0.75, at most observer_speedup_max times")
    observer_speedup_max: float = num(3.0, 1.0, 10.0, doc="see observer_mass_kg")
    prefilter_hz: float = num(0.0, 0.0, 50.0, doc="two first-order low-passes on the angle before the observer "
                              "(the cable's fast vibration); 0: none")
    observer_angle: str = choice("encoder", ("encoder", "filtered"), doc="the angle the force observers are fed: "
                                 "the homed encoder (the precise sensor; its zero follows the Hall), or the angle "
                                 "filter's output. The filter has no force in its model and a response of its own "
                                 "(18 % overshoot to a step, about 15 Hz): fed it, the observer read that response "
                                 "as force, and with the lean following the force the loop rang at rest on light "
                                 "payloads (10 kg on 2.8 m, cable vibration off: 37 mm/s rms against 3 on the encoder)")
    observer_input: str = choice("command", ("command", "blend", "fused"), doc="the cart acceleration the observer is "
                                 "fed: the commanded one through the drive's lag, the fused one (commanded corrected by "
                                 "the measured: the angle filter's own input), or blend: the fused one while the "
                                 "admittance is at rest, the commanded one while it moves, each taken over in "
                                 "observer_blend_s. On the filter's angle (observer_angle filtered) the commanded one "
                                 "let the loop ring at rest with an observer of 2.5 Hz or more (10 kg on 2.8 m, cable "
                                 "vibration off, 37 mm/s rms; fused and blend 0.6; on the encoder, shipped, 3); the "
                                 "fused one walked light payloads on long cables back up to 11 mm after 8 N for 1.5 s "
                                 "(command and blend up to 2.9); blend on the vibration's noise at rest let 10 kg "
                                 "on 2.8 m creep 8 mm at 5 mm/s 3 s after a shove (seed 2; command at rest 1.2 s after)")
    observer_blend_s: float = num(0.3, 0.0, 5.0, doc="see observer_input: the time blend takes to go from one "
                                  "input to the other (0: at once; a noise kick of the admittance at rest then "
                                  "switched it, and a light payload on a short cable wandered 6 mm)")
    damping_Nspm: float = num(22.0, 1.0, 1000.0, doc="B_h: the force per speed a person needs at steady speed")
    damping_lag_ratio: float = num(1.0, 0.0, 5.0, doc="the damping force B_h v follows the speed with a lag of this "
                                   "times L B_h / (m g), the time the cable's lean needs to carry it without the cart "
                                   "backing away from the push (at most m / B_h: the admittance no less damped than "
                                   "zeta 0.5); 0: at once (the cart backed away from a shove of a light payload)")
    brake_decel_mps2: float = num(0.8, 0.05, 5.0, doc="the stop after a release decelerates at most this much (the "
                                  "cable leans a / g while it does): faster payloads take longer")
    stop_time_ratio: float = num(2.5, 0.5, 20.0, doc="the stop after a release takes this times sqrt(L/g) (at "
                                 "least): a minimum-jerk stop this slow ends at rest with no swing and the cart "
                                 "never backing up (2.5 and more)")
    brake_force_N: float = num(1.2, 0.0, 100.0, doc="below this estimated force for release_time_s the operator "
                               "has let go")
    repush_force_N: float = num(3.0, 0.0, 100.0, doc="a stop under way is given up for the admittance only when "
                                "the force estimate along the motion passes this for a quarter of release_time_s "
                                "(hysteresis against its noise)")
    release_time_s: float = num(0.2, 0.0, 5.0, doc="see brake_force_N: a hand easing off for a moment while "
                                "it holds a speed has not let go")
    release_ratio: float = num(0.5, 0.0, 0.9, doc="let go also when the force estimate along the motion falls "
                               "below this share of what holds the admittance's speed (F_db + B v) for "
                               "release_time_s while the payload carries more than half that speed; with it a stop "
                               "under way is given up when the estimate rises repush_force_N above its lowest "
                               "since the stop began, and after a stop the cart is held at rest for the force "
                               "observer's settling time unless pushed past repush_force_N; 0: brake_force_N "
                               "alone, as the law was before")
    release_observer_hz: float = num(4.0, 0.0, 20.0, doc="a second force observer, this fast with "
                                     "release_prefilter_hz in front, decides the let-go, and where its mean over "
                                     "release_time_s reads less than release_ratio of the first's force the "
                                     "admittance takes that mean (a push that has ended: the first, 1 Hz, still holds "
                                     "it for half a second); its noise (the cable's vibration, several N) the mean "
                                     "averages; used where it is faster than the first (every payload with the "
                                     "shipped values); 0: the first decides")
    release_prefilter_hz: float = num(8.0, 0.0, 50.0, doc="see release_observer_hz: two first-order "
                                      "low-passes on its angle and cart acceleration (the cable's vibration, which a "
                                      "faster observer lets through as force); 0: none")
    start_force_N: float = num(0.6, 0.0, 50.0, doc="cooperation is refused while the force estimate on the "
                               "payload is above this when it is asked for (a hand on it, or an uncommissioned "
                               "angle zero the law would follow)")
    start_wait_s: float = num(1.0, 0.0, 10.0, doc="a cooperation request waits this long for the force "
                              "estimate to fall below start_force_N (the observer settling after homing, a hand "
                              "taken off), then is refused")
    force_deadband_N: float = num(1.0, 0.0, 50.0, doc="force taken as nobody pushing (estimate noise, "
                                  "calibration residual)")
    min_mass_kg: float = num(5.0, 0.1, 100.0, doc="the force is scaled by the estimated mass, at least this "
                             "(an empty hook still follows a hand)")
    omega_ratio: float = num(1.5, 1.0, 10.0, lo_open=True, doc="sway poles: omega_n / sqrt(g/L), all three "
                             "placed (p1 = omega_n, with the angle rate)")


@dataclass(frozen=True)
class LimitsConfig:
    velocity_max_mps: float = num(1.0, 0.01, 1.6, doc="cart speed, each axis (wire limit 1.64 m/s)")
    acceleration_max_mps2: float = num(2.0, 0.05, 20.0, doc="cart acceleration, each axis")
    wall_margin_m: float = num(0.05, 0.0, 1.0, doc="virtual walls stand this far inside the workspace")
    winch_velocity_max_mps: float = num(0.6, 0.01, 1.6)
    winch_acceleration_max_mps2: float = num(2.0, 0.05, 20.0)
    reaction_time_s: float = num(0.03, 0.0, 1.0, doc="an axis runs on this long at its speed after a command "
                                 "(drive velocity-loop lag, feedback delay): the wall curves leave room for it")


@dataclass(frozen=True)
class CartConfig:
    accel_blend_hz: float = num(5.0, 0.1, 100.0, doc="measured correction of the commanded cart acceleration")


@dataclass(frozen=True)
class WinchConfig:
    disagreement_limit_m: float = num(0.05, 0.001, 1.0, doc="drum encoder vs Hall length")
    disagreement_time_s: float = num(0.5, 0.0, 10.0, doc="how long a disagreement must last to be a fault")
    accel_blend_hz: float = num(5.0, 0.1, 100.0, doc="measured correction of the commanded winch acceleration")
    hall_offset_m: float = num(0.0, -0.1, 0.1, doc="Hall length reading less the true length (pivot to "
                               "attachment): taken off every Hall length; commissioning measures it (crane-calibrate)")
    move_speed_mps: float = num(0.45, 0.01, 1.6, doc="autonomous vertical moves (the pendant's target length): "
                                "at most this fast")
    move_acceleration_mps2: float = num(1.8, 0.05, 20.0, doc="autonomous vertical moves: at most this acceleration")
    move_jerk_mps3: float = num(12.0, 2.0, 1000.0, doc="autonomous vertical moves: at most this jerk")
    move_position_gain_per_s: float = num(3.0, 0.0, 50.0, doc="autonomous vertical moves: the cable length's error "
                                          "to the move's reference, fed back")


@dataclass(frozen=True)
class VerticalConfig:
    method: str = choice("fusion", ("fusion", "individual", "accelerometer"),
                         doc="payload axial acceleration estimate (paper section V-A)")
    sigma_e1_mps2: float = num(0.012, 1e-4, 100.0, lo_open=True, doc="confidence in cable-length acceleration")
    sigma_e2_mps2: float = num(0.00061, 1e-4, 100.0, lo_open=True, doc="confidence in the centripetal term")
    sigma_e3_mps2: float = num(0.00012, 1e-4, 100.0, lo_open=True, doc="confidence in the gravity term")
    sigma_e4_mps2: float = num(0.00038, 1e-4, 100.0, lo_open=True, doc="confidence in the cart acceleration term")
    sigma_e5_mps2: float = num(0.0097, 1e-4, 100.0, lo_open=True, doc="confidence in the accelerometer")
    tension_align_hz: float = num(50.0, 0.0, 1000.0, doc="the tension the force and mass estimates use passes "
                                  "a first-order low-pass at this corner: the accelerometer's output filter (its "
                                  "capacitor), so both have its latency; 0: the raw tension")
    accel_bias_time_s: float = num(0.5, 0.0, 1000.0, doc="the fusion takes the accelerometer's drift out first: "
                                   "the reconciliation residual low-passed over this time; 0: none (the "
                                   "paper's static reconciliation)")
    accel_axial_gain: float = num(1.0, 0.8, 1.2, doc="the accelerometer's axial reading at rest over the gravity it "
                                  "feels (its sensitivity and zero at 1 g, within +-10 % for an ADXL330): every "
                                  "reading is divided by it; commissioning measures it (crane-calibrate)")


@dataclass(frozen=True)
class MassConfig:
    forgetting_factor: float = num(0.998, 0.9, 1.0, doc="RLS lambda (1: no forgetting)")
    initial_variance_kg2: float = num(1e4, 1e-3, 1e8)
    unloaded_kg: float = num(2.0, 0.0, 50.0, doc="below: nothing on the hook")
    rating_kg: float = num(45.0, 1.0, 1000.0, doc="payload rating")
    overload_margin: float = num(0.1, 0.0, 1.0, doc="overload above rating x (1 + margin)")
    settle_time_s: float = num(0.5, 0.0, 10.0, doc="estimate must run this long before float is allowed")
    quiet_angle_deg: float = num(1.0, 0.05, 10.0, doc="the mass is learned only with the cable this close to "
                                 "vertical (no hand pushing the load)")
    quiet_rate_degps: float = num(3.0, 0.1, 100.0, doc="... and swinging slower than this")
    quiet_force_N: float = num(8.0, 0.5, 200.0, doc="... and, once there is a mass, its force estimate below this "
                               "(a hand on the load is not mass)")
    relearn_time_s: float = num(3.0, 0.1, 60.0, doc="a quiet load whose tension stays off the mass this long is a "
                                "new payload: the mass is estimated again")
    payload_change_N: float = num(40.0, 5.0, 1000.0, doc="in float: a force estimate beyond this for "
                                  "payload_change_time_s is a payload change, not a person (who needs B_v v_max, "
                                  "30 N, to float at full speed): float stops and holds, the mass is estimated again")
    payload_change_time_s: float = num(0.3, 0.002, 10.0, doc="see payload_change_N; about M_v / B_v, the time "
                                       "the admittance takes to reach its speed")
    payload_change_wall_time_s: float = num(2.0, 0.002, 60.0, doc="at the bottom end of the vertical range, where "
                                            "a person may press the load down a moment and nothing moves: a "
                                            "downward force beyond payload_change_N this long is a payload change "
                                            "(at the top end none is)")


@dataclass(frozen=True)
class FloatConfig:
    virtual_mass_kg: float = num(6.0, 0.1, 1000.0, doc="M_v of the admittance: with the stiffness k of the "
                                 "operator's arm it makes a resonance damped by (B_v + c) / (2 sqrt(k M_v)); "
                                 "light enough for a stiff arm (firmware/control/vertical.py)")
    virtual_damping_Nspm: float = num(50.0, 1.0, 1e4, doc="B_v of the admittance")
    force_deadband_N: float = num(3.0, 0.0, 100.0)
    force_filter_hz: float = num(3.5, 0.5, 250.0, doc="corner of the Butterworth low-pass on the operator-force "
                                 "estimate before the admittance: well below the rope's axial mode (17-70 Hz "
                                 "over 10-45 kg and the vertical range on a 6 mm rope), well above what a "
                                 "person does with his arms")
    force_filter_order: int = num(2, 1, 4, doc="order of that Butterworth (1: first-order low-pass)")
    min_length_m: float = num(0.75, 0.1, 10.0, doc="top of the vertical range (shortest cable)")
    max_length_m: float = num(1.75, 0.2, 20.0, doc="bottom of the vertical range (longest cable)")


@dataclass(frozen=True)
class SafetyConfig:
    sensor_timeout_cycles: int = num(5, 1, 1000, doc="SYNC periods without a good frame from a 500 Hz source")
    pendant_timeout_cycles: int = num(75, 1, 10000, doc="three pendant periods at 20 Hz")
    e2e_error_limit: int = num(5, 1, 1000, doc="leaky bucket of counter/CRC errors: fault when it reaches this")
    e2e_leak_cycles: int = num(100, 1, 100000, doc="good cycles that drain one error")
    e2e_slow_error_limit: int = num(10, 1, 100000, doc="second, slow bucket: persistent low-rate errors trip it")
    e2e_slow_leak_cycles: int = num(1000, 1, 10000000, doc="good cycles that drain one error of the slow "
                                    "bucket: rates above one error per this many cycles trip it")
    max_counter_step: int = num(3, 1, 15, doc="largest alive-counter step taken (AUTOSAR E2E P1 "
                                "MaxDeltaCounter): up to this minus one frames lost; a larger step is a wrong "
                                "sequence")
    resync_frames: int = num(2, 0, 15, doc="frames in order needed after a wrong sequence before data is taken again")
    slack_tension_N: float = num(20.0, 0.0, 500.0, doc="tension below this with a load on the hook is a slack cable")
    drive_enable_cycles: int = num(25, 1, 10000, doc="a drive not in operation enabled this long while it should be is a drive fault")
    overrun_limit: int = num(5, 1, 1000, doc="loop overruns in a row (work past the next deadline) that make a fault")
    late_wakeup_limit_s: float = num(0.03, 0.004, 1.0, doc="a wake-up this long after its deadline (the process was "
                                                          "paused) is a loop fault; below the drives' 50 ms watchdog")
    wall_breach_m: float = num(0.02, 0.0, 1.0, doc="beyond the workspace by more than this is a fault")
    stop_deceleration_mps2: float = num(1.5, 0.05, 20.0, doc="controlled stop ramp (within the acceleration limits)")
    standstill_mps: float = num(0.005, 0.0, 0.1, doc="below this every axis counts as stopped")
    stop_timeout_s: float = num(3.0, 0.1, 60.0, doc="a controlled stop that takes longer disables the drives anyway")


@dataclass(frozen=True)
class PlausibilityConfig:
    """Checks that a value is physically possible, beyond its range and its counter."""

    frozen_time_s: float = num(0.1, 0.004, 10.0, doc="a noisy signal (Hall angle or length, tension, "
                               "acceleration) repeating the same code this long with a live counter is frozen")
    nis_limit: float = num(1000.0, 2.0, 1e6, doc="mean Kalman innovation ratio (2 dof, expected 2 at rest) beyond "
                           "this is implausible; a brisk push on a light load on a short cable reaches 30 (the model "
                           "does not know the hand), lost encoder counts or a jump far more")
    pair_limit: float = num(20.0, 1.0, 1e6, doc="mean (encoder - Hall)^2 over their noise variance (expected 1) "
                            "beyond this is a sensor fault: a Hall offset step, a noisy or a stuck sensor")
    pair_offset_limit_deg: float = num(0.2, 0.01, 10.0, doc="the encoder less the Hall, averaged over "
                                       "pair_offset_time_s, beyond this is a sensor fault: counts lost or gained "
                                       "by the encoder (its zero then follows the Hall only over zero_track_time_s, "
                                       "and 4 counts, 0.36 deg, read as 2.8 N on 45 kg walked an untouched payload "
                                       "230 mm), a slip, a small Hall offset step. Its noise, averaged, is about 0.014 "
                                       "deg with the datasheet's Hall; at least 10 times that is taken (hall_noise_deg)")
    pair_offset_time_s: float = num(0.5, 0.01, 10.0, doc="see pair_offset_limit_deg")
    pair_offset_share: float = num(0.015, 0.0, 0.5, doc="pair_offset_limit_deg is raised by this share of the "
                                   "cable angle: the Hall's nonlinearity the calibration leaves (the simulator's "
                                   "cubic term is 1.3 % at 30 deg: 0.38 deg, pushed into a wall at 29 deg)")
    nis_window_s: float = num(0.1, 0.004, 10.0, doc="averaging time of the innovation ratio")
    position_error_m: float = num(0.01, 0.0005, 1.0, doc="a drive's position against its integrated velocity "
                                  "(a leaky sum over position_window_s)")
    position_window_s: float = num(0.2, 0.004, 10.0, doc="see position_error_m")
    follow_error_mps: float = num(0.1, 0.005, 2.0, doc="a drive's velocity against its command (through the "
                                  "drive's lag) beyond this for follow_time_s: the drive does not follow")
    follow_time_s: float = num(0.1, 0.004, 10.0, doc="see follow_error_mps")
    drive_lag_s: float = num(0.012, 0.0, 1.0, doc="first-order lag of the drives' velocity loops, for the "
                             "following check")
    tension_noise_N: float = num(20.0, 1.0, 5000.0, doc="the tension's change from one period to the next, rms "
                                 "over residual_time_s, beyond this is a noisy load cell (healthy: about 1 N)")
    accel_residual_mps2: float = num(0.6, 0.05, 100.0, doc="the accelerometer against the model's payload "
                                     "acceleration, rms over residual_time_s, beyond this (healthy runs: 0.27 at "
                                     "most, a light load on a short cable pushed briskly)")
    residual_time_s: float = num(0.3, 0.004, 10.0, doc="averaging time of the residuals; also how long the "
                                 "winch drive may disagree")
    winch_drive_disagreement_m: float = num(0.05, 0.001, 2.0, doc="the winch drive's position against the "
                                            "cable length it wound since homing")


@dataclass(frozen=True)
class BusSection:
    interface: str = choice("socketcan", INTERFACES, doc="python-can interface: socketcan on the crane PC")
    channel: str = text("can0")
    bitrate_bps: int = num(1_000_000, 10_000, 1_000_000, doc="for adapters that set it; SocketCAN takes it from ip link")

    def bus_config(self) -> BusConfig:
        return BusConfig(self.interface, self.channel, self.bitrate_bps)


@dataclass(frozen=True)
class ServiceConfig:
    realtime_priority: int = num(0, 0, 99, doc="SCHED_FIFO priority of the loop; 0 leaves the normal scheduler")
    cpu: int = num(-1, -1, 1023, doc="pin the loop to this CPU; -1 leaves it free")
    lock_memory: bool = flag(False, doc="mlockall, so no page fault stalls a cycle")
    spin_us: int = num(200, 0, 1000, doc="busy-wait this long before each deadline instead of sleeping (wake-up jitter)")
    collect_timeout_us: int = num(1000, 100, 1900, doc="how long after SYNC to wait for the nodes' frames")
    lockstep_timeout_s: float = num(0.25, 0.005, 10.0, doc="lockstep: longest wait for a period's frames")
    stats_interval_s: float = num(0.0, 0.0, 3600.0, doc="print loop statistics this often; 0: on SIGUSR1 and at exit only")
    watchdog_interval_s: float = num(0.5, 0.01, 60.0, doc="systemd watchdog keep-alive (when run under systemd)")


@dataclass(frozen=True)
class DrivesConfig:
    """The three CiA 402 drives (node IDs 1, 2, 3: X bridge, Y trolley, Z winch)."""

    counts_per_m_x: float = num(100_000.0, 1.0, 1e9, doc="bridge drive: position counts (0x6064) per metre "
                                "of travel, its encoder and gearing (a site value)")
    counts_per_m_y: float = num(100_000.0, 1.0, 1e9, doc="trolley drive: counts per metre")
    counts_per_m_z: float = num(100_000.0, 1.0, 1e9, doc="winch drive: counts per metre of cable")
    startup: bool = flag(True, doc="the service brings the drives up as their NMT master before its loop "
                         "(boot-up, identity against the EDS, SDO configuration read back, NMT start); off: "
                         "the drives are taken as configured and started already")
    boot_timeout_s: float = num(10.0, 0.1, 600.0, doc="start-up: how long to wait for each drive's boot-up")
    sdo_timeout_s: float = num(0.5, 0.01, 30.0, doc="start-up: one SDO answer")
    eds: str = text("", doc="the drives' EDS; empty: the generic CiA 402 EDS shipped with the product "
                    "(dbc/cia402_drive.eds)")
    mode: str = choice("cyclic_sync_velocity", ("cyclic_sync_velocity", "profile_velocity"),
                       doc="mode of operation 0x6060 written at start-up")
    heartbeat_timeout_s: float = num(0.125, 0.01, 10.0, doc="consumer time of each drive's heartbeat (its "
                                     "producer time 0x1017 is 50 ms): silent this long after it was first "
                                     "heard, the drive is lost (a drive fault)")
    drive_consumer_s: float = num(0.03, 0.02, 10.0, doc="what start-up writes into each drive's consumer "
                                  "time of the firmware's heartbeat (0x1016:01; the firmware sends it every "
                                  "10 ms): the firmware silent this long, each drive does what 0x6007 says "
                                  "(a quick stop) and sends EMCY 0x8130")
    quick_stop_deceleration_mps2: float = num(2.5, 0.1, 50.0, doc="the drives' own quick stop (0x6085, written "
                                              "at start-up in each drive's counts/s^2 by its counts per metre): "
                                              "what stops an axis on a communication loss (0x6007) or a quick-stop "
                                              "command; at least the controlled stop's deceleration")
    reconfigure_timeout_s: float = num(5.0, 0.5, 600.0, doc="a drive that reset mid-run is configured again "
                                       "on the operator's fault reset (outside the loop); the reset applies "
                                       "once it is operational with its TPDO1 back, or lapses after this long")
    fault_reset_timeout_s: float = num(0.25, 0.01, 1.0, doc="a drive in FAULT leaves it on the control word's "
                                       "fault reset (bit 7, set from the operator's press, taken at the next "
                                       "SYNC, held while the drive is in fault): the press is held until it has, "
                                       "or lapses after this long with the drive still in fault (its cause not "
                                       "gone); a drive does it in one or two periods, the rest is room for lost "
                                       "frames and a stalled bus or drive (0.05 s lapsed on a loaded machine)")

    def counts_per_m(self, axis: str) -> float:
        return {"X": self.counts_per_m_x, "Y": self.counts_per_m_y, "Z": self.counts_per_m_z}[axis]


@dataclass(frozen=True)
class BlackBoxConfig:
    enabled: bool = flag(False, doc="keep a rotating recording of every frame seen and sent")
    path: str = text("/var/log/crane-assist/blackbox.log", doc="suffix picks the format (.log, .asc, .blf ...)")
    max_bytes: int = num(20_000_000, 10_000, 10_000_000_000, doc="size of one file")
    keep_files: int = num(5, 1, 1000, doc="files kept: the recording never exceeds max_bytes x keep_files")


@dataclass(frozen=True)
class Config:
    bus: BusSection = field(default_factory=BusSection)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    blackbox: BlackBoxConfig = field(default_factory=BlackBoxConfig)
    drives: DrivesConfig = field(default_factory=DrivesConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    angle_sensor: AngleSensorConfig = field(default_factory=AngleSensorConfig)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    angle_processing: AngleProcessingConfig = field(default_factory=AngleProcessingConfig)
    horizontal: HorizontalConfig = field(default_factory=HorizontalConfig)
    cooperation: CooperationConfig = field(default_factory=CooperationConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    cart: CartConfig = field(default_factory=CartConfig)
    winch: WinchConfig = field(default_factory=WinchConfig)
    vertical: VerticalConfig = field(default_factory=VerticalConfig)
    mass: MassConfig = field(default_factory=MassConfig)
    float: FloatConfig = field(default_factory=FloatConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)

    def with_(self, **sections: dict[str, Any]) -> Config:
        """A copy with some fields changed, validated: ``with_(horizontal={"zeta": 0.5})``."""
        merged = as_dict(self)
        for section, values in sections.items():
            if section in REMOVED_SECTIONS:
                raise ConfigError([f"[{section}]: no longer exists ({REMOVED_SECTIONS[section]})"])
            if section not in merged:
                raise ConfigError([f"unknown section [{section}]"])
            if not isinstance(values, dict):
                raise ConfigError([f"{section} = {values!r}: must be a mapping of keys"])
            _merge(merged[section], values)
        return from_dict(merged)


def _merge(into: dict, over: dict) -> None:
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


#: sections that do not change what the cycle computes (where it runs, what it records)
NOT_BEHAVIOUR = ("bus", "service", "blackbox")


def fingerprint(cfg: Config) -> str:
    """A hash of everything that shapes the cycle's outputs: two configurations with
    the same fingerprint compute the same commands from the same frames."""
    behaviour = {k: v for k, v in as_dict(cfg).items() if k not in NOT_BEHAVIOUR}
    return hashlib.sha256(json.dumps(behaviour, sort_keys=True).encode()).hexdigest()[:16]


def _cross_checks(cfg: Config) -> list[str]:
    problems = []
    g, fl = cfg.geometry, cfg.float
    if g.cable_length_min_m >= g.cable_length_max_m:
        problems.append(f"geometry.cable_length_min_m = {g.cable_length_min_m}: must be below "
                        f"geometry.cable_length_max_m = {g.cable_length_max_m}")
    if not g.cable_length_min_m <= fl.min_length_m < fl.max_length_m <= g.cable_length_max_m:
        problems.append(f"float.min_length_m = {fl.min_length_m}, float.max_length_m = {fl.max_length_m}: "
                        f"must satisfy {g.cable_length_min_m} <= min < max <= {g.cable_length_max_m}")
    if cfg.safety.stop_deceleration_mps2 > cfg.limits.acceleration_max_mps2:
        problems.append(f"safety.stop_deceleration_mps2 = {cfg.safety.stop_deceleration_mps2}: must not "
                        f"exceed limits.acceleration_max_mps2 = {cfg.limits.acceleration_max_mps2}")
    if cfg.drives.quick_stop_deceleration_mps2 < cfg.safety.stop_deceleration_mps2:
        problems.append(f"drives.quick_stop_deceleration_mps2 = {cfg.drives.quick_stop_deceleration_mps2}: must "
                        f"not be below safety.stop_deceleration_mps2 = {cfg.safety.stop_deceleration_mps2} "
                        "(the drives' own stop, when the firmware is gone, would be the longer one)")
    if not cfg.blackbox.path.endswith(TRACE_SUFFIXES):
        problems.append(f"blackbox.path = {cfg.blackbox.path!r}: its suffix picks the format, one of "
                        f"{', '.join(TRACE_SUFFIXES)}")
    if 2 * cfg.limits.wall_margin_m >= min(g.workspace_x_m, g.workspace_y_m):
        problems.append(f"limits.wall_margin_m = {cfg.limits.wall_margin_m}: leaves no workspace")
    return problems


#: keys of earlier layouts: old name -> new name (None: the key is gone, it never
#: shaped what the cycle computes). Old files get a message naming the new key;
#: recordings' configurations are upgraded (``upgrade``) so a replay can compare them.
RENAMED = {
    ("angle_sensor", "hall1_offset_rad"): ("angle_sensor", "x", "hall_offset_rad"),
    ("angle_sensor", "hall1_gain"): ("angle_sensor", "x", "hall_gain"),
    ("angle_sensor", "hall2_offset_rad"): ("angle_sensor", "y", "hall_offset_rad"),
    ("angle_sensor", "hall2_gain"): ("angle_sensor", "y", "hall_gain"),
    ("winch", "hall_noise_m"): None,
    ("winch", "encoder_noise_m"): None,
    ("winch", "length_accel_noise_mps2"): None,
}
#: sections of earlier layouts that are gone: the cycle rate is the network's (the DBC's SYNC)
REMOVED_SECTIONS = {"cycle": "the period is the DBC's SYNC cycle time"}


def upgrade(data: dict[str, Any]) -> dict[str, Any]:
    """A configuration mapping of an earlier layout in this one (for recordings' meta).

    A recording made at another cycle rate than the network's keeps its [cycle]
    section, which this layout rejects: it cannot be taken for this configuration."""
    out = copy.deepcopy(data)
    if isinstance(out.get("cycle"), dict) and out["cycle"].get("rate_hz") == 1 / PERIOD_S:
        del out["cycle"]
    for (section, key), new in RENAMED.items():
        values = out.get(section)
        if not isinstance(values, dict) or key not in values:
            continue
        value = values.pop(key)
        if new is not None and isinstance(values.setdefault(new[1], {}), dict):
            values[new[1]].setdefault(new[2], value)
    return out


def _old_keys(data: dict[str, Any]) -> list[str]:
    problems = [f"[{s}]: no longer exists ({why})" for s, why in REMOVED_SECTIONS.items() if s in data]
    for (section, key), new in RENAMED.items():
        if isinstance(data.get(section), dict) and key in data[section]:
            problems.append(f"{section}.{key}: renamed {'.'.join(new)}" if new else
                            f"{section}.{key}: no longer exists (it was never used)")
    return problems


def from_dict(data: dict[str, Any], source: str = "configuration") -> Config:
    """Build and validate a Config from a mapping of sections; raises ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError([f"must be a mapping of sections, not {type(data).__name__}"], source)
    problems = _old_keys(data)
    if problems:  # name them, and what else is wrong
        data = {k: v for k, v in data.items() if k not in REMOVED_SECTIONS}
        data = {k: ({kk: vv for kk, vv in v.items() if (k, kk) not in RENAMED} if isinstance(v, dict) else v)
                for k, v in data.items()}
    built = build_sections(Config, data, problems)
    if problems:
        raise ConfigError(problems, source)
    cfg = Config(**built)
    problems = _cross_checks(cfg)
    if problems:
        raise ConfigError(problems, source)
    return cfg


def load(path: str | Path | None = None) -> Config:
    """Load and validate a TOML configuration (the shipped default when no path)."""
    path = Path(path) if path else DEFAULT_PATH
    return from_dict(read_toml(path), str(path))


def defaults_as_toml() -> str:
    """The defaults as a commented TOML file (how default.toml was written)."""
    lines = ["# Crane assist firmware configuration. Every key is optional: its default is shown.",
             "# Units are in the names (_m, _s, _deg, _hz, _N, _kg ...). Unknown keys are errors.", ""]
    cfg = Config()
    for sf in fields(Config):
        lines.extend(toml_lines(getattr(cfg, sf.name), sf.name))
    return "\n".join(lines)
