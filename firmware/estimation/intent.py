"""The operator's horizontal force, estimated from the cable dynamics (one axis).

The payload hangs on the cable below the cart. Per axis, with the cart
acceleration u, the operator's force F on the payload and its mass m, the
linearised pendulum is

    L theta_dd = -g theta - u + F / m                  (SPEC 4, paper eq. 8 with F)

so the operator's specific force f = F / m = g theta + u + L theta_dd: a free
swing has f = 0 whatever its size, a push has f != 0 whatever the sway. The
observer carries f as a third state next to theta and theta_dot (a constant
disturbance, as in a disturbance observer) and corrects all three from the
fused angle:

    e = theta_meas - theta^
    theta^'     = theta_dot^ + l1 e
    theta_dot^' = (-g theta^ - u + f^) / L + l2 e
    f^'         = l3 e

Its error dynamics have the characteristic polynomial
s^3 + l1 s^2 + (g/L + l2) s + l3/L; the gains place all three poles at
-w_o: l1 = 3 w_o, l2 = 3 w_o^2 - g/L, l3 = L w_o^3, recomputed when the length
changes. w_o sets how fast a push is seen against how much of the angle
noise and the cable's vibration reaches the estimate (it falls as
(w_o / w)^3 above w_o).

A prefilter (two first-order low-passes) in front takes the angle and the cart
acceleration alike: the pendulum is linear, so the filtered angle obeys the
same equation driven by the filtered acceleration and the filtered force, and
the estimate is of the force through the prefilter, later but not wrong. (On
the angle alone, the observer would compare a late angle with an acceleration
on time, and read their mismatch as force: an estimate falling back past zero
by a tenth of a shove's peak.)
"""
from __future__ import annotations

import math

from ..units import G


class IntentObserver:
    """theta, theta_dot and the operator's specific force f = F / m of one axis."""

    def __init__(self, bandwidth_hz: float, dt_s: float, length_m: float, prefilter_hz: float = 0.0):
        self.w_o = 2 * math.pi * bandwidth_hz
        self.dt_s = dt_s
        # two first-order low-passes on the angle in front (0: none): the cable's own fast
        # vibration is an angle the payload does not have, and L theta_dd amplifies it
        self._alpha = 1.0 - math.exp(-2 * math.pi * prefilter_hz * dt_s) if prefilter_hz > 0 else 1.0
        self._length_m = -1.0
        self.set_length(length_m)
        self.reset(0.0)

    def set_bandwidth(self, bandwidth_hz: float) -> None:
        """A new observer bandwidth (the gains follow at the next step)."""
        w = 2 * math.pi * bandwidth_hz
        if abs(w - self.w_o) > 1e-9:
            self.w_o, self._length_m = w, -1.0

    def set_length(self, length_m: float) -> None:
        if abs(length_m - self._length_m) < 1e-3:
            return
        w, L = self.w_o, length_m
        self._length_m = L
        self.l1, self.l2, self.l3 = 3 * w, 3 * w * w - G / L, L * w ** 3
        self._inv_l = 1.0 / L

    def reset(self, theta_rad: float, at_rest: bool = False) -> None:
        """The cable at ``theta_rad``; ``at_rest``: still there (homed on a still cable), so
        something holds it there: f = g theta. Otherwise no force."""
        self.theta = theta_rad
        self.rate = 0.0
        self.force_mps2 = G * theta_rad if at_rest else 0.0
        self._lp = [theta_rad, theta_rad]
        self._lp_u = [0.0, 0.0]

    def step(self, theta_meas_rad: float | None, cart_accel_mps2: float, length_m: float) -> float:
        """One period; returns f^ (m/s^2, the operator's force per kg of payload). ``theta_meas_rad``
        None: no angle this period, the states run on the model uncorrected (the angle's
        prefilter holds)."""
        self.set_length(length_m)
        lp, lu, a = self._lp, self._lp_u, self._alpha
        if theta_meas_rad is not None:
            lp[0] += a * (theta_meas_rad - lp[0])
            lp[1] += a * (lp[0] - lp[1])
        if a < 1.0:
            lu[0] += a * (cart_accel_mps2 - lu[0])
            lu[1] += a * (lu[0] - lu[1])
        else:
            lu[1] = cart_accel_mps2
        dt, e = self.dt_s, (lp[1] - self.theta if theta_meas_rad is not None else 0.0)
        th, rate, f = self.theta, self.rate, self.force_mps2
        self.theta = th + dt * (rate + self.l1 * e)
        self.rate = rate + dt * ((f - G * th - lu[1]) * self._inv_l + self.l2 * e)
        self.force_mps2 = f + dt * self.l3 * e
        return self.force_mps2


class PayloadTrack:
    """The payload's horizontal speed, acceleration and jerk once nobody pushes it (one axis),
    fitted to its recent positions, where a stop after a let-go starts from.

    The payload is at p = x + L sin(theta) (the cart's position and the fused angle, both
    nearly free of lag); with no hand on it, the cable alone accelerates it: p_dd = -g
    tan(theta). Over the last ``window_s`` (the let-go had to last that long, so his force is
    off it) p less the double integral of that acceleration is a straight line whose slope,
    plus the acceleration's integral, is the payload's speed now. It is a least-squares fit
    of a tenth of a second or more of positions, so the angle's noise reaches the speed as a
    few millimetres per second; the force observers' own rates lag a shove by 70-100 ms
    (their force state still holds the push), which is a tenth of the payload's speed.

    Only the samples are kept each period (a ring, O(1)); the fit is computed when asked
    (once per let-go)."""

    def __init__(self, window_s: float, dt_s: float):
        self.dt_s = dt_s
        n = max(round(window_s / dt_s), 3)
        self._p, self._a = [0.0] * n, [0.0] * n
        self.reset()

    def reset(self) -> None:
        self._filled = self._next = 0

    def step(self, cart_position_m: float, theta_rad: float, length_m: float) -> None:
        i = self._next
        self._p[i] = cart_position_m + length_m * math.sin(theta_rad)
        self._a[i] = -G * math.tan(theta_rad)
        self._next = (i + 1) % len(self._p)
        self._filled = min(self._filled + 1, len(self._p))

    @property
    def ready(self) -> bool:
        return self._filled == len(self._p)

    def state(self, cart_speed_mps: float, length_m: float) -> tuple[float, float, float]:
        """The payload's speed, acceleration and jerk now (m/s, m/s^2, m/s^3): its speed fitted
        over the window (which must be full), the cable's acceleration -g theta, and its rate of
        change from theta_dot = (p_dot - x_dot) / L."""
        v = self.speed()
        i = (self._next - 1) % len(self._a)
        return v, self._a[i], -G * (v - cart_speed_mps) / length_m

    def speed(self) -> float:
        """The payload's speed now (m/s), fitted over the window; the window must be full."""
        n, dt, start = len(self._p), self.dt_s, self._next
        v = d = 0.0  # the cable's acceleration integrated once and twice from the window's start
        a_prev = self._a[start]
        s_t = s_z = s_tt = s_tz = 0.0
        for k in range(n):
            j = (start + k) % n
            a = self._a[j]
            if k:
                v_prev = v
                v += 0.5 * (a_prev + a) * dt
                d += 0.5 * (v_prev + v) * dt
            a_prev = a
            t, z = k * dt, self._p[j] - d
            s_t += t
            s_z += z
            s_tt += t * t
            s_tz += t * z
        slope = (n * s_tz - s_t * s_z) / (n * s_tt - s_t * s_t)
        return slope + v
