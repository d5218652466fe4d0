"""Controllers: horizontal (main + cart controller), limits, float mode.

``control`` is the cycle's control phase: per cart axis the mode's law (or the
stop ramp, or holding still), for the winch float mode (or its ramp to rest);
``limits.limit_commands`` is the last line of defence after it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode

from ..config import Config
from ..estimation import Estimates
from ..estimation.cable_angle import deadband
from ..inputs import CycleInputs
from ..modes import PendantRequest, lift_inhibited
from ..safety import ACTIVE_MODES
from ..units import G
from .cooperation import REST_SPEED_MPS
from .gains import Gains, autonomous_gains, baseline_gain, cooperation_gains
from .horizontal import AUTONOMOUS, COOPERATION
from .limits import limit_velocity, ramp_to_zero, stop_step


@dataclass(slots=True)
class Control:
    """What the control phase decided (before the last limits)."""

    commands: list[float]               # X, Y, Z velocity, m/s (winch: positive pays out)
    control_angle_rad: tuple[float, float]  # the angle each cart controller saw
    cooperation: Gains
    autonomous: Gains


SETTLE_PERIODS = 2 * math.pi  # the observer's settling after a stop, in 1 / w_o


def gains(length_m: float, config: Config) -> tuple[Gains, Gains]:
    """(cooperation, autonomous) gains for the measured length (eq. 21, eq. 26)."""
    h = config.horizontal
    L = length_m * h.gain_length_factor
    if config.cooperation.law == "intent":  # the sway damped with all three poles placed
        coop = cooperation_gains(L, h.zeta, config.cooperation.omega_ratio, True)
    else:
        coop = cooperation_gains(L, h.zeta, h.cooperation_omega_ratio, h.cooperation_angle_rate_gain)
    auto = autonomous_gains(L, h.zeta, h.autonomous_omega_ratio)
    if not h.autonomous_angle_feedback:
        auto = Gains(auto.k_x, auto.k_v, 0.0, 0.0)
    return coop, auto


#: the untouched estimate's average at rest: a first-order low-pass of 2 s
REST_ALPHA = PERIOD_S / 2.0
#: at rest the cart's position is held, with this gain times sqrt(g/L) on its error (per second): the
#: slow pole pair it adds to the sway loop is damped (zeta about 0.6 on the longest cable) and a
#: couple of seconds slow, so the hold takes no part in the sway's damping
REST_HOLD_RATIO = 0.25


def _rest_hold(ax, v_a: float, x: float, payload: tuple[float, float], length_m: float) -> float:
    """The speed that holds the cart under where the payload came to rest (0 while it moves).

    At rest the law has no position in it: the cart's speed follows K_theta / K_v times any
    error of the angle against the lean (8 m/s per rad on a 2.8 m cable: a fused angle 0.015 deg
    off crept the cart 2 mm/s), and a payload a stop left moving a few mm/s went on with the
    cart under it (10 kg on 2 m: 4.4 mm/s, walked back). Latched at the payload's position
    (``payload``: its position x + L theta and its speed) once the admittance and the payload
    are both at rest (slower than REST_SPEED_MPS, no stop under way; the cart may still be short
    of the payload), until the admittance moves at twice that; such errors then leave the cart
    millimetres off."""
    if abs(v_a) < REST_SPEED_MPS and not ax.admittance.stopping and abs(payload[1]) < REST_SPEED_MPS:
        if ax.rest_hold_m is None:
            ax.rest_hold_m = payload[0]
    elif abs(v_a) > 2.0 * REST_SPEED_MPS:  # (hysteresis: the force estimate's noise on a light payload)
        ax.rest_hold_m = None
    if ax.rest_hold_m is None:
        return 0.0
    return REST_HOLD_RATIO * math.sqrt(G / length_m) * (ax.rest_hold_m - x)


def _damping_lag(damping_Nspm: float, mass_kg: float, length_m: float, config: Config) -> float:
    """The lag of the admittance's damping force behind its speed. The damping is carried by
    the cable's lean, theta = B v / (m g): with the force at once, the lean must grow at
    B a / (m g) as the speed does, and the cart under it move at v - L B a / (m g), backwards at
    a push's start (on 10 kg at 2.8 m, 0.63 s times the acceleration: 0.46 m/s away from a 30 N
    shove, the payload 0.35 m ahead of it and beyond its reach at the let-go). Lagged by
    L B / (m g) the lean grows no faster than the cart can build it moving forwards; bounded by
    m / B (the admittance then a damping ratio of 0.5). On 45 kg it is 0.14 s at 2.8 m."""
    r = config.cooperation.damping_lag_ratio
    if r <= 0.0 or mass_kg <= 0.0:
        return 0.0
    return min(r * length_m * damping_Nspm / (mass_kg * G), mass_kg / damping_Nspm)


def _pinned(ax, cmd: float, at_wall: bool, push: float, x: float, config: Config) -> float:
    """Pushed into a wall: the cart stays at it (it does not back away to damp the swing his
    push keeps up there; his hands hold the payload), until he pushes it away or lets go (then
    it is held there: ``wall_hold_m``). The command, kept from backing away."""
    if at_wall:
        ax.pinned = 1 if push > 0.0 else -1
    elif ax.pinned and push * ax.pinned <= -config.cooperation.repush_force_N:
        ax.pinned = 0
    if ax.pinned and cmd * ax.pinned < 0.0:
        cmd = ax.controller.hold_command(0.0, x)
    if ax.pinned and abs(push) < config.cooperation.brake_force_N:
        ax.wall_hold_m, ax.pinned = x, 0
    return cmd


#: cooperation taken over at rest with the payload swinging about the cart by more than this (m,
#: the swing's amplitude) holds the cart at the swing's centre on the autonomous law until the
#: swing is below SWING_DONE_M for SWING_DONE_S, or his force, averaged over SWING_PUSH_TAU_S,
#: passes repush_force_N: the law by intent has no position, and its sway loop alone brought a
#: 150-200 mm swing (an autonomous move's stop left it) to rest 170-310 mm from where it swung
#: about, the cart travelling as far by itself
SWING_HOLD_M = 0.01
SWING_DONE_M = 0.005
SWING_DONE_S = 0.5
SWING_PUSH_TAU_S = 0.2


#: in a stop and while held after it, the lean also brakes the payload's speed error against
#: the reference at this times sqrt(g/L) per second
STOP_SPEED_RATIO = 0.5


def _lean(ax, v_a: float, a_a: float, payload_mps: float, length_m: float) -> float:
    """The cable angle that moves the payload as the admittance's reference does (flatness of
    the pendulum: p_dd = f - g theta, so theta_eq = (f - a_a) / g).

    While it stops and is held after a stop nobody pushes: f is then what the estimate read
    untouched at rest (the angle zero's residual, REST_ALPHA), not the estimate, which carries
    the stop's own transient and, on a light payload, degrees of noise (+-2.7 N on 12 kg is
    +-2.3 deg: the sway loop followed it and set the payload swinging at rest). And the lean
    then also brakes the payload's measured speed against the reference, STOP_SPEED_RATIO
    sqrt(g/L) times its error (p_dd = f - g theta: a first-order loop on the error, slower
    than the sway's poles): the cart lags the stop's plan a little, and the payload ended it
    8-10 mm/s short of rest, coasting on with the cart under it (45 kg at 2.5 m after 15 N:
    below 5 mm/s 2.02 s after the let-go, 1.37 s with it)."""
    adm, f = ax.admittance, ax.intent.force_mps2
    if adm.stopping or adm.settling:
        k = STOP_SPEED_RATIO * math.sqrt(G / length_m)
        return (ax.rest_force_mps2 - a_a + k * (payload_mps - v_a)) / G
    if v_a == 0.0:
        ax.rest_force_mps2 += REST_ALPHA * (f - ax.rest_force_mps2)
    return (f - a_a) / G


def _holds(ax, push: float, x: float, config: Config) -> None:
    """The holds of the law by intent on the autonomous law at ``wall_hold_m``: taken over at
    rest with the payload swinging, the cart is held at the swing's centre until it has died
    out; let go at a wall, at the wall. Either ends on a clear push (his again, for a while: not
    the swing's reading as a force)."""
    if ax.entering:
        ax.entering = False
        if ax.admittance.velocity_mps == 0.0 and ax.swing.amplitude_m > SWING_HOLD_M:
            # held where it swings about: under the cart (a hand on it ends the hold, below)
            ax.wall_hold_m, ax.swing_hold, ax.swing_quiet, ax.hold_force_N = x, True, 0, 0.0
    if ax.swing_hold:  # until the swing has died out, or he pushes: on his force's mean (on a
        # light payload its noise, +-2 N on 10 kg at 2.8 m, broke any run of samples past the
        # threshold, and a steady 4 N push was held for 3 s, the cart pulling it back after)
        ax.swing_quiet = ax.swing_quiet + 1 if ax.swing.amplitude_m < SWING_DONE_M else 0
        ax.hold_force_N += (push - ax.hold_force_N) * PERIOD_S / SWING_PUSH_TAU_S
        if ax.swing_quiet * PERIOD_S >= SWING_DONE_S or abs(ax.hold_force_N) >= config.cooperation.repush_force_N:
            ax.wall_hold_m, ax.swing_hold, ax.hold_push = None, False, 0
        return
    if ax.wall_hold_m is not None:
        ax.hold_push = ax.hold_push + 1 if abs(push) >= config.cooperation.repush_force_N else 0
        if ax.hold_push * PERIOD_S >= 2.5 * config.cooperation.release_time_s:
            ax.wall_hold_m, ax.hold_push, ax.swing_hold = None, 0, False


def _carts(s, inp: CycleInputs, est: Estimates, coop: Gains, auto: Gains, theta_ctl, config: Config) -> list[float]:
    h, mode = config.horizontal, s.mode
    positions, speeds = est.cart_position_m, est.cart_velocity_mps
    # autonomous targets inside the walls, whatever the pendant sends
    targets = ((inp.pendant.target_x_m, inp.pendant.target_y_m) if inp.pendant else positions)
    targets = tuple(ax.limits.clamp_target(t) for ax, t in zip(s.carts, targets))
    cmd = [0.0, 0.0]
    for i, ax in enumerate(s.carts):
        ctl, drive = ax.controller, getattr(inp, ax.drive_field)
        if mode in (FirmwareMode.COOPERATION, FirmwareMode.AUTONOMOUS) and drive is not None:
            theta = est.theta_rad[i]
            if mode == FirmwareMode.COOPERATION and h.controller == "fixed_gain":
                cmd[i] = ctl.step_fixed_gain(baseline_gain(h.baseline_tuned_length_m, h.baseline_zeta),
                                             theta, positions[i])
            elif mode == FirmwareMode.COOPERATION and config.cooperation.law == "intent":
                lo, hi = ax.limits.wall_speed(positions[i], PERIOD_S)
                adm, L = ax.admittance, est.control_length_m * h.gain_length_factor
                push, v_max, fast = est.operator_force_xy_N[i], ax.limits.v_max_mps, est.release_force_xy_N
                # the observer's angle rate (its model has his force in it: far less noisy than the filter's)
                rate = ax.intent.rate
                at_wall = (push > 0.0 and hi < v_max and ax.admittance.velocity_mps >= hi - 1e-9) or \
                    (push < 0.0 and -lo < v_max and ax.admittance.velocity_mps <= lo + 1e-9)
                _holds(ax, push, positions[i], config)
                if ax.wall_hold_m is not None:
                    # let go at a wall: held there (the autonomous law on the cart's position)
                    # while the swing his push left dies out, instead of following it away
                    cmd[i] = ctl.step(AUTONOMOUS, coop, auto, theta, rate, positions[i], speeds[i],
                                      ax.wall_hold_m, L)
                    adm.reset(0.0)
                    ax.rest_hold_m = None
                    ax.held = True
                    continue
                # the payload's motion now (p = x + L theta, p_dd = f - g theta), where a stop
                # starts from once he has let go (no force on it then, whatever the late estimate says)
                payload = (speeds[i] + L * rate, -G * theta, -G * rate)
                # after a stop the observer's force carries the stop's own transient for about
                # 2 pi / w_o (its three poles): held at rest that long, unless he pushes
                adm.settle_cycles = round(SETTLE_PERIODS / ax.intent.w_o / PERIOD_S)
                adm.damping_lag_s = _damping_lag(adm.damping, est.force_mass_kg, L, config)
                v_a, a_a = adm.step(push, est.force_mass_kg, L, lo, hi, payload, fast[i] if fast else None,
                                    partial(ax.track.state, speeds[i], L) if ax.track.ready else None)
                # the cable angle that moves the payload as the reference does, and the cart
                # speed and acceleration that give it
                hold = _rest_hold(ax, v_a, positions[i], (positions[i] + L * math.sin(theta), payload[0]), L)
                lean = _lean(ax, v_a, a_a, payload[0], L)
                lean_rate, lean_acc = -adm.jerk_mps3 / G, -adm.snap_mps4 / G
                # (the autonomous law, blended out, on the angle and rate it ran on: in a hold here
                # the observer's, in its mode the control angle and the filter's rate)
                auto_angle = (theta, rate) if ax.held else (theta_ctl[i], est.theta_dot_radps[i])
                cmd[i] = ctl.step(COOPERATION, coop, auto, theta - lean, rate - lean_rate, positions[i],
                                  speeds[i], targets[i], L, v_a - L * lean_rate + hold, a_a - L * lean_acc,
                                  auto_angle)
                cmd[i] = _pinned(ax, cmd[i], at_wall, push, positions[i], config)
            else:
                law = AUTONOMOUS if mode == FirmwareMode.AUTONOMOUS else COOPERATION
                intent = h.assist_gain_mps_per_rad * deadband(theta, ax.control_angle.width)
                cmd[i] = ctl.step(law, coop, auto, theta_ctl[i], est.theta_dot_radps[i], positions[i],
                                  speeds[i], targets[i], est.control_length_m, intent)
            if not (mode == FirmwareMode.COOPERATION and config.cooperation.law == "intent"):
                # (cooperation taken over from autonomous starts at the speed the move carried the
                # payload at: the cart's measured speed at rest is the vibration's jitter, +-20 mm/s
                # on 30 kg, which the admittance followed away for a second)
                ax.admittance.reset(ctl.reference_mps if mode == FirmwareMode.AUTONOMOUS else speeds[i])
                ax.release_holds()
        elif mode == FirmwareMode.CONTROLLED_STOP or (mode in ACTIVE_MODES and drive is None):
            decel = config.safety.stop_deceleration_mps2
            # (a silent drive's position is unknown: its ramp alone)
            cmd[i] = stop_step(ax.commanded, decel, positions[i], ax.limits, PERIOD_S) if drive is not None \
                else ramp_to_zero(ax.commanded, decel, PERIOD_S)
            ctl.hold(positions[i], cmd[i])
            ax.admittance.reset(cmd[i])
            ax.release_holds()
        else:
            ctl.hold(positions[i], 0.0)
            ax.admittance.reset(0.0)
            ax.release_holds()
    return cmd


def _winch(s, inp: CycleInputs, est: Estimates, req: PendantRequest, config: Config) -> float:
    w, mode, decel = s.winch, s.mode, config.safety.stop_deceleration_mps2
    watch = s.mass_watch
    if watch.hold and est.mass_valid and not req.float_on:
        watch.hold = False  # weighed again, and float released: a new press floats again
    floating = (mode in ACTIVE_MODES and req.float_on and est.mass_valid and inp.load_cell is not None
                and est.length_ok and not watch.hold)
    if floating and not s.float_active and abs(est.operator_force_N) > 0.5 * config.mass.payload_change_N:
        # float would start on a force no hand gives a still load: the payload changed
        # since it was weighed (a part added or taken off): weigh it again first
        watch.hold, watch.changed_at_start, floating = True, True, False
        s.mass.reset()
    if floating and not s.float_active:
        w.float_ctl.reset(w.commanded)
    s.float_active = floating
    if floating:
        w.move.reset(math.nan, 0.0)
        cmd = w.float_ctl.step(est.operator_force_N, est.cable_length_m)
        if lift_inhibited(s, est) and cmd < 0.0:  # no lifting: at most a ramp out of a lift
            cmd = max(cmd, stop_step(w.commanded, decel, est.cable_length_m, w.limits, PERIOD_S))
            w.follow(cmd)
        return cmd
    if mode == FirmwareMode.AUTONOMOUS and est.length_ok and inp.drive_z is not None:
        # to the pendant's target length (0: none, the length held), from the cable as it is
        if w.move.length_m != w.move.length_m:
            w.move.reset(est.cable_length_m, w.commanded)
        cmd = w.move.step(inp.pendant.target_length_m if inp.pendant else 0.0, est.cable_length_m)
        cmd = limit_velocity(cmd, w.commanded, est.cable_length_m, w.limits, PERIOD_S)  # walls, as float's
        if lift_inhibited(s, est) and cmd < 0.0:  # no lifting: at most a ramp out of a lift
            cmd = max(cmd, stop_step(w.commanded, decel, est.cable_length_m, w.limits, PERIOD_S))
            w.move.reset(est.cable_length_m, cmd)
        w.float_ctl.reset(cmd)
        return cmd
    w.move.reset(math.nan, 0.0)
    if mode in ACTIVE_MODES or mode == FirmwareMode.CONTROLLED_STOP:
        cmd = stop_step(w.commanded, decel, est.cable_length_m, w.limits, PERIOD_S) if est.length_ok \
            else ramp_to_zero(w.commanded, decel, PERIOD_S)
        w.float_ctl.reset(cmd)
        return cmd
    w.float_ctl.reset(0.0)
    return 0.0


def control(s, inp: CycleInputs, est: Estimates, req: PendantRequest, config: Config) -> Control:
    """The control phase: the gains for the length, each cart's command, the winch's."""
    length = est.control_length_m
    if s.gains_length_m != length:  # recomputed when the length changes, only then
        s.gains_length_m, s.gains = length, gains(length, config)
    coop, auto = s.gains
    x, y = s.carts
    th = est.theta_rad
    theta_ctl = (x.control_angle.step(th[0]), y.control_angle.step(th[1])) if est.angle_ready else (0.0, 0.0)
    cmd = _carts(s, inp, est, coop, auto, theta_ctl, config)
    cmd.append(_winch(s, inp, est, req, config))
    return Control(cmd, theta_ctl, coop, auto)
