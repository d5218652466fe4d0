"""Estimators: cable angle, cable length, cart motion, payload acceleration and mass.

``estimate`` is the cycle's estimation phase: from one period's checked frames
to an ``Estimates``, advancing every estimator of the state. It decides no
fault: it reports the health the supervision judges (monitors past their
limits, values out of their physical range).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.dbc import PERIOD_S

from ..config import Config
from ..inputs import CycleInputs
from ..units import DEG, finite
from .cable_angle import beta1, beta1_rate
from .vertical import axial_terms, operator_force, payload_acceleration

METHODS = ("accelerometer", "individual", "fusion")


@dataclass(slots=True)
class Estimates:
    """What the estimators make of one period."""

    # cable length
    length_ok: bool            # homed and finite
    cable_length_m: float      # L_c, pivot to attachment (the nominal length until homed)
    payload_length_m: float    # L_p = L_c + delta_cm
    control_length_m: float    # L_p within the plausible range: what gains and filters use
    winch_disagreement: bool   # drum encoder and Hall length apart past their limit
    # the carts as their drives report them (0 for a silent drive)
    cart_position_m: tuple[float, float]
    cart_velocity_mps: tuple[float, float]
    # cart and winch accelerations (commanded, corrected by the measured)
    cart_accel_mps2: tuple[float, float]
    winch_accel_mps2: float
    # cable angle
    angle_ready: bool          # both axes were homed before this period
    theta_rad: tuple[float, float]
    theta_dot_radps: tuple[float, float]
    enc_hall_rad: tuple[float, float]
    angle_disagreement: bool   # an encoder and its Hall apart past their limit
    beta1_rad: float
    # vertical
    payload_accel_by_method: dict[str, float]
    payload_accel_mps2: float  # a(L_p) by the configured method
    tension_N: float           # NaN without a load-cell frame
    mass_kg: float
    mass_valid: bool           # the estimate has run long enough to be used
    loaded: bool               # a valid mass above the unloaded threshold is on the hook
    operator_force_N: float    # f_H, positive lifting; 0 before there is a mass
    mass_instant_kg: float     # T / (-a), low-passed: what hangs now (NaN before a load-cell frame)
    mass_relearned: bool       # the payload was found changed this period: the mass is estimated again
    # the operator's horizontal force on the payload (N, X and Y), from the cable dynamics
    operator_force_xy_N: tuple[float, float]
    force_mass_kg: float       # the mass that scales it (the estimate, at least cooperation.min_mass_kg)
    force_tension_N: float = math.nan  # the tension the force and mass use (aligned with the accelerometer)
    accel_bias_mps2: float = 0.0       # the accelerometer's drift the fusion takes out of its reading
    # the same force from the let-go's faster observer (cooperation.release_observer_hz), where it is
    # faster than the first; None: the first decides the let-go too
    release_force_xy_N: tuple[float, float] | None = None


def _velocity(drive) -> float | None:
    return drive.velocity_mps if drive is not None else None



def _length(s, inp: CycleInputs, config: Config) -> tuple[bool, float, float, float, bool]:
    g = config.geometry
    winch, length = inp.winch, s.winch.length
    tripped = False
    if winch is not None and "WINCH_SENSOR" in inp.fresh:
        length.step(winch.cable_enc_m, winch.cable_hall_m)
        tripped = length.homed and s.winch.monitor.step(length.length_m, winch.cable_hall_m)
    length_ok = length.homed and finite(length.length_m)
    L_c = length.length_m if length_ok else s.winch.nominal_length_m
    L_p = L_c + g.payload_cm_offset_m
    L_ctl = min(max(L_p, g.cable_length_min_m), g.cable_length_max_m)
    return length_ok, L_c, L_p, L_ctl, tripped


def _vertical(s, inp: CycleInputs, config: Config, thetas, rates, beta: float, cart_acc, winch_acc: float,
              L_p: float, length_ok: bool) -> tuple:
    g, v, m_cfg = config.geometry, config.vertical, config.mass
    beta_dot = beta1_rate(thetas[0], thetas[1], rates[0], rates[1])
    terms = axial_terms(thetas[0], beta, rates[0], beta_dot, winch_acc, cart_acc[0], cart_acc[1],
                        g.accel_distance_m)
    acc = inp.accelerometer
    a_meas = acc.accel_z_mps2 / v.accel_axial_gain if acc is not None else terms.e1_length + terms.e2_centripetal \
        + terms.e3_gravity + terms.e4_cart
    # the accelerometer's drift, learned from fresh readings while the terms are good
    sig = s.vertical_signals
    a_fused_in = None
    if acc is not None:
        a_fused_in = sig.track(a_meas, terms) if "ACCELEROMETER" in inp.fresh and length_ok \
            and s.carts[0].homed and s.carts[1].homed else a_meas - sig.bias_mps2
    sigmas = (v.sigma_e1_mps2, v.sigma_e2_mps2, v.sigma_e3_mps2, v.sigma_e4_mps2, v.sigma_e5_mps2)
    a_est = {m: payload_acceleration(m, terms, a_meas, g.accel_distance_m, L_p, sigmas, a_fused_in)
             for m in METHODS}
    a_p = a_est[v.method]
    lc = inp.load_cell
    tension = lc.tension_N if lc is not None else math.nan
    # what the force and the mass use: the tension with the accelerometer's latency (the
    # supervision judges the raw reading)
    t_aligned = sig.align(tension if lc is not None and "LOAD_CELL" in inp.fresh else math.nan)
    if lc is not None and t_aligned != t_aligned:
        t_aligned = tension
    settle = round(m_cfg.settle_time_s / PERIOD_S)
    # the mass is learned while the load is quiet: nobody pushes it, nothing moves it
    quiet_angle, quiet_rate = m_cfg.quiet_angle_deg * DEG, m_cfg.quiet_rate_degps * DEG
    quiet = (lc is not None and not s.float_active and tension > config.safety.slack_tension_N and length_ok
             and finite(a_p) and a_p < -1.0 and s.winch.commanded == 0.0 and s.carts[0].homed
             and s.carts[1].homed and abs(thetas[0]) < quiet_angle and abs(thetas[1]) < quiet_angle
             and abs(rates[0]) < quiet_rate and abs(rates[1]) < quiet_rate)
    relearned = s.mass_watch.learn(s.mass, quiet, s.mass.updates >= settle, t_aligned, a_p)
    # what hangs now; the overload check judges it from when the length and the angles are
    # homed (before, a_p is the nominal geometry's and the first readings may be any)
    weighed = s.mass_watch.weigh(t_aligned if lc is not None else math.nan, a_p,
                                 length_ok and s.carts[0].homed and s.carts[1].homed)
    instant = weighed if lc is not None and finite(a_p) else math.nan
    mass_valid = s.mass.updates >= settle
    mass = s.mass.mass_kg
    # no force estimate before there is a mass to subtract
    f_h = operator_force(t_aligned, mass, a_p) if lc is not None and s.mass.updates else 0.0
    loaded = mass_valid and mass > m_cfg.unloaded_kg
    return a_est, a_p, tension, mass, mass_valid, loaded, f_h, instant, relearned, t_aligned


def estimate(s, inp: CycleInputs, config: Config) -> Estimates:
    """The estimation phase: length, accelerations, angles, payload acceleration, mass, force."""
    length_ok, L_c, L_p, L_ctl, winch_tripped = _length(s, inp, config)
    x, y = s.carts
    dx, dy = inp.drive_x, inp.drive_y
    positions = (dx.position_m if dx else 0.0, dy.position_m if dy else 0.0)
    speeds = (dx.velocity_mps if dx else 0.0, dy.velocity_mps if dy else 0.0)
    cart_acc = (x.accel.step(_velocity(dx), x.commanded_accel), y.accel.step(_velocity(dy), y.commanded_accel))
    winch_acc = s.winch.accel.step(_velocity(inp.drive_z), s.winch.commanded_accel)
    angle_ready = x.homed and y.homed  # before this period's homing steps
    fresh = inp.cable_angle if "CABLE_ANGLE" in inp.fresh else None
    track_zero = not s.faults
    th1, rate1, enc_hall1, tripped1 = x.estimate_angle(fresh, cart_acc[0], L_ctl, track_zero)
    th2, rate2, enc_hall2, tripped2 = y.estimate_angle(fresh, cart_acc[1], L_ctl, track_zero)
    thetas, rates = (th1, th2), (rate1, rate2)
    homed = x.homed and y.homed  # (after this period's homing steps)
    for ax, p, th in ((x, positions[0], th1), (y, positions[1], th2)):
        if homed:
            ax.track.step(p, th, L_ctl)
        else:
            ax.track.reset()
    beta = beta1(th1, th2)
    vertical = _vertical(s, inp, config, thetas, rates, beta, cart_acc, winch_acc, L_p, length_ok)
    mass, mass_valid, instant = vertical[3], vertical[4], vertical[7]
    scale = mass if mass_valid else (instant if finite(instant) else 0.0)
    scale = max(scale, config.cooperation.min_mass_kg)
    forces = (scale * x.intent.force_mps2, scale * y.intent.force_mps2)
    # the observer's noise is in m/s^2, the deadband and the release in N: a lighter payload
    # affords a faster observer for the same noise in N (and needs it: a newton leans its
    # cable further, so a release swings it back sooner)
    c = config.cooperation
    hz = c.observer_hz * min(max((c.observer_mass_kg / scale) ** 0.75, 1.0), c.observer_speedup_max)
    x.intent.set_bandwidth(hz)
    y.intent.set_bandwidth(hz)
    # (a light payload's first observer runs as fast already, with no prefilter's lag)
    fast = x.release is not None and c.release_observer_hz > hz
    release = (scale * x.release.force_mps2, scale * y.release.force_mps2) if fast else None
    return Estimates(length_ok, L_c, L_p, L_ctl, winch_tripped, positions, speeds, cart_acc, winch_acc,
                     angle_ready, thetas, rates, (enc_hall1, enc_hall2), tripped1 or tripped2, beta, *vertical[:9],
                     forces, scale, force_tension_N=vertical[9],
                     accel_bias_mps2=s.vertical_signals.bias_mps2, release_force_xy_N=release)
