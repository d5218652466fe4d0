"""The winch's two laws: float mode, the admittance M_v v_dot + B_v v = f_H (SPEC 6, paper
Fig. 7-8), and autonomous vertical moves to the pendant's target length."""
from __future__ import annotations

import math

from ..estimation.cable_angle import deadband
from .limits import AxisLimits, limit_velocity


class Butterworth:
    """A Butterworth low-pass of ``order`` at ``corner_hz`` (bilinear transform with the
    corner pre-warped), as biquad sections in cascade (and one first-order section for an
    odd order), direct form II transposed. Order 1 is the first-order low-pass
    y += (1 - exp(-2 pi f dt)) (x - y), the filter's shape before orders were offered.
    ``reset(value)`` puts every section at rest on ``value``."""

    def __init__(self, corner_hz: float, order: int, dt_s: float):
        self.order = max(1, int(order))
        self.sections: list[tuple[float, ...]] = []
        if self.order == 1:
            self.alpha = 1.0 - math.exp(-2.0 * math.pi * corner_hz * dt_s)
        else:
            k = math.tan(math.pi * corner_hz * dt_s)  # pre-warped analogue corner, times dt/2
            for i in range(self.order // 2):
                # the analogue pole pair's damping: 2 sin((2 i + 1) pi / (2 n))
                a1 = 2.0 * math.sin((2 * i + 1) * math.pi / (2 * self.order))
                norm = 1.0 + a1 * k + k * k
                b0 = k * k / norm
                self.sections.append((b0, 2 * b0, b0, 2.0 * (k * k - 1.0) / norm, (1.0 - a1 * k + k * k) / norm))
            if self.order % 2:
                norm = 1.0 + k
                self.sections.append((k / norm, k / norm, 0.0, (k - 1.0) / norm, 0.0))
        self.reset(0.0)

    def reset(self, value: float) -> None:
        self.y = value
        # the transposed form's two states at rest on a constant input and output v: with unit
        # DC gain, z1 = v (1 - b0), z2 = v (b2 - a2)
        self._z = [[value * (1.0 - b0), value * (b2 - a2)] for b0, _, b2, _, a2 in self.sections]

    def step(self, x: float) -> float:
        if self.order == 1:
            self.y += self.alpha * (x - self.y)
            return self.y
        for (b0, b1, b2, a1, a2), z in zip(self.sections, self._z):
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        self.y = x
        return x


class FloatAdmittance:
    """Operator force in, winch velocity out (positive pays cable out, i.e. lowers).

    The vertical range is a pair of virtual walls on the cable length.
    """

    def __init__(self, virtual_mass_kg: float, virtual_damping_Nspm: float, force_deadband_N: float,
                 limits: AxisLimits, dt_s: float, force_filter_hz: float = 8.0, force_filter_order: int = 1):
        self.mass = virtual_mass_kg
        self.damping = virtual_damping_Nspm
        self.force_deadband = force_deadband_N
        self.limits = limits
        self.dt_s = dt_s
        self.v_up = 0.0
        self.v_cmd = 0.0
        # the force estimate carries the noise of every acceleration term: smooth it a
        # little, well above what a person does with his arms
        self.filter = Butterworth(force_filter_hz, force_filter_order, dt_s)
        self.force = 0.0
        #: the last command was held back by a virtual wall (an end of the vertical range)
        self.at_wall = False

    def reset(self, winch_velocity_mps: float = 0.0) -> None:
        self.v_up = -winch_velocity_mps
        self.v_cmd = winch_velocity_mps
        self.filter.reset(0.0)
        self.force = 0.0

    def step(self, operator_force_N: float, cable_length_m: float) -> float:
        self.force = self.filter.step(operator_force_N)
        f = deadband(self.force, self.force_deadband)
        self.v_up += self.dt_s * (f - self.damping * self.v_up) / self.mass
        lo, hi = self.limits.wall_speed(cable_length_m, self.dt_s)
        self.at_wall = not lo < -self.v_up < hi and min(abs(lo), abs(hi)) < self.limits.v_max_mps
        v = limit_velocity(-self.v_up, self.v_cmd, cable_length_m, self.limits, self.dt_s)
        self.v_up = -v  # anti-windup against the limits
        self.v_cmd = v
        return v


class WinchMove:
    """An autonomous vertical move: the cable length to the pendant's target (0: none, the
    winch holds the length it had), as commercial assist devices offer it.

    The reference is a trapezoid (at most ``speed``, ``accel``; it brakes on
    sqrt(2 a d), so it lands on the target at rest) smoothed by two first-order lags of
    tau = 2.2 a / (e jerk): monotone, so it never passes the target; no faster and no
    harder than the trapezoid; and the jerk of even a direct turn from +a to -a stays
    below ``jerk``. The command is the reference's speed with the length's error to the
    reference fed back, never faster than ``speed``; the wall curve of the vertical range
    then applies as to every winch command. The target is kept inside the range; with
    no target (taken over moving, or the target withdrawn, 0) it stops where it can and
    holds there, outside the range if the cable is (it is not taken into it). Positive speeds
    pay cable out (lower), as everywhere on the winch.
    """

    def __init__(self, limits: AxisLimits, speed_mps: float, accel_mps2: float, jerk_mps3: float,
                 position_gain_per_s: float, dt_s: float):
        self.limits = limits
        self.speed = min(speed_mps, limits.v_max_mps)
        self.accel = min(accel_mps2, limits.a_max_mps2)
        self.gain = position_gain_per_s
        self.dt_s = dt_s
        self.tau_s = 2.2 * self.accel / (math.e * jerk_mps3)
        self._alpha = 1.0 - math.exp(-dt_s / self.tau_s)
        self.reset(math.nan, 0.0)

    def reset(self, length_m: float, velocity_mps: float) -> None:
        """Start from the cable as it is, moving at ``velocity_mps`` (NaN: at the first
        step): the lags as a steady ramp at that speed leaves them, so the reference's speed
        goes on from it."""
        lead = velocity_mps * self.tau_s
        self._trapezoid = [length_m + 2.0 * lead, velocity_mps]  # position, speed
        self._lag = [length_m + lead, length_m]
        self._requested = False  # a target of the pendant's is being followed
        self.target_m = self._stopping_point()
        self.length_m = length_m  # the reference
        self.speed_mps = velocity_mps
        self.accel_mps2 = 0.0

    def _stopping_point(self) -> float:
        """Where the trapezoid comes to rest braking now: held there when no target is
        asked for (taken over moving, or the pendant's target withdrawn mid-move). Inside the
        vertical range, or no further outside it than the cable is: with no target the cable is
        not taken into the range (clamped into it, a cable of 2.7 m was wound up 0.95 m at up to
        0.45 m/s the moment autonomous began, the pendant asking for no height)."""
        r, v = self._trapezoid
        if r != r:
            return r
        lim = self.limits
        return min(max(r + v * abs(v) / (2.0 * self.accel), min(lim.lower_m, r)), max(lim.upper_m, r))

    def step(self, target_m: float, cable_length_m: float) -> float:
        """One period: the winch speed for ``target_m`` (0: none, hold)."""
        if self.length_m != self.length_m:
            self.reset(cable_length_m, 0.0)
        if target_m > 0.0:
            self.target_m, self._requested = self.limits.clamp_target(target_m), True
        elif self._requested:  # withdrawn: stop where it can and hold there
            self.target_m, self._requested = self._stopping_point(), False
        dt, a = self.dt_s, self.accel
        r, v = self._trapezoid
        e = self.target_m - r
        want = math.copysign(min(self.speed, math.sqrt(2.0 * a * abs(e))), e)
        v += min(max(want - v, -a * dt), a * dt)
        if v * e > 0.0 and abs(v * dt) >= abs(e):  # lands this period: on the target, at rest
            r, v = self.target_m, 0.0
        else:
            r += v * dt
        self._trapezoid[:] = (r, v)
        lag, k = self._lag, self._alpha
        lag[0] += k * (r - lag[0])
        lag[1] += k * (lag[0] - lag[1])
        if v == 0.0 and abs(lag[0] - r) < 1e-10 and abs(lag[1] - r) < 1e-10:
            lag[0] = lag[1] = r  # settled: at rest exactly
        speed = (lag[1] - self.length_m) / dt
        self.accel_mps2, self.speed_mps, self.length_m = (speed - self.speed_mps) / dt, speed, lag[1]
        # (the length's error fed back never makes it faster than its speed: a length
        # estimate that froze, or a drive that stalls, is not chased)
        return min(max(self.speed_mps + self.gain * (self.length_m - cable_length_m), -self.speed), self.speed)
