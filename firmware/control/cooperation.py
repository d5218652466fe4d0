"""Cooperation by intent: an admittance on the operator's estimated force (one axis).

The operator's force F^ (estimation.intent: f^ from the cable dynamics, times
the payload mass) drives a virtual mass and damper,

    M_h v_a' + B v_a = db(F^)

whose velocity v_a is the speed the operator asks for. At steady speed he
pushes F = F_db + B v whatever the cable length and the payload; a push feels
the inertia M_h. Once he lets go (|F^| below ``brake_force_N`` for
release_time_s, or eased off, below) a minimum-jerk stop brings the payload to
rest where it was left, instead of coasting on B alone.

The estimate falls behind the hand: at 1 Hz it passes brake_force_N about 0.8 s
after a let-go from 15 N. So a let-go is also seen when, along the motion, the
force's mean over release_time_s falls below ``release_ratio`` times what holds
the admittance's speed (F_db + B v), judged on a second, faster estimate where
there is one (``release_force_N``: a 4 Hz observer, prefiltered against the
cable's vibration, on payloads whose own observer is slower): it sees a let-go
0.1-0.2 s after the hand is off, with several newtons of noise about zero that the
mean averages out (every sample below, as this was once judged, never came).
Where that mean reads less than release_ratio of the first estimate, the
admittance follows the mean (a push that has ended, which the first still holds
for half a second: the cart chased it). A
clear pull on the first estimate is no let-go (his to steer by), and the
easing-off counts only at speeds that take more than brake_force_N to hold and
while the payload still carries more than half of v_a (a light payload's lean
has braked it already by then, and it comes to rest on the admittance). A stop
so begun is given up when the first estimate along the motion rises
repush_force_N above the lowest it has fallen to since, for a quarter of
release_time_s (a pull slows it as the stop does; one noisy sample is no push).
A let-go is judged only while moving. The stop is planned from the payload's
own speed, acceleration and jerk (``stop_from``: fitted to its positions, where
the observers' rates lag); from a payload braking already (a light one's lean,
g theta) it is made short enough to stay one way (|a0| T <= 2.5 |v0|), or the
quintic would carry the payload past rest and back; within its bounds it is as
short as the cart under the payload can fly (``flyable_stop_time``: one way,
within its acceleration limit). After a stop the cart
is held at rest for the observer's settling time (2 pi / w_o, passed in as
``settle_cycles``), unless he pushes again: the stop's own accelerations leave
a transient in F^ that would start it again.

The cart does not follow v_a alone: the main controller's state feedback damps
the sway around the angle the push holds. With the admittance's acceleration
a_r = v_a', the cable leans at theta_eq = (f - a_r) / g when the cart follows
v_a exactly (L theta_dd = -g theta - u + f with u = a_r), so

    u = a_r + K_v (v_a - x_dot) + K_theta (theta - theta_eq) + K_theta_p theta_dot

In the coordinates w = x_dot - v_a, phi = theta - theta_eq this is the
cooperation law of SPEC 5 with all three poles placed: the sway is damped as
fast as the poles say, and the operator's force does not appear as sway (so the
cart does not fight him), nor sway as his force (so it does not walk back
after a release: there is no learned zero to undo).
"""
from __future__ import annotations

import math

from ..estimation.cable_angle import deadband
from ..units import G

#: the minimum-jerk stop from (v0, a0) to rest keeps one sign of speed for |a0| T <= 2.5 |v0| (a0
#: against v0; 2.75 turns back by 0.2 % of v0, 4 by 13 %): a payload braking already is stopped
#: no slower, or the plan would reverse it (walk it back)
MONOTONE_STOP = 2.5
#: and never shorter than this times sqrt(L/g) (a twelfth of the pendulum's period)
SHORTEST_STOP = 0.5
#: a stop shortened to what the cart can fly is made this much longer (the plan is of the linear pendulum)
STOP_MARGIN = 1.05
#: an admittance slower than this (m/s) is at rest: let go from it, it is 0 at once, with no stop
#: planned (from the payload track's noise one would be, millimetres per second it never had, and
#: the cart moved them)
REST_SPEED_MPS = 0.005
#: and the cart is asked for at most this share of its acceleration limit (the rest for the sway feedback)
STOP_ACCEL_SHARE = 1.0


def stop_plan(v0: float, a0: float, j0: float, duration_s: float) -> tuple[float, ...]:
    """Coefficients of v(tau) = sum c_k tau^k, tau = t / T: from (v0, a0, j0) to rest
    (speed, acceleration and jerk 0) in T, the minimum-jerk quintic."""
    T = duration_s
    c0, c1, c2 = v0, a0 * T, 0.5 * j0 * T * T
    s, d, e = -(c0 + c1 + c2), -(c1 + 2 * c2), -2 * c2
    return c0, c1, c2, 10 * s - 4 * d + 0.5 * e, -15 * s + 7 * d - e, 6 * s - 3 * d + 0.5 * e


def plan_at(c: tuple[float, ...], tau: float) -> tuple[float, float, float, float]:
    """The stop plan's speed and its first three derivatives in tau at ``tau`` (divide them by
    T, T^2, T^3 for the acceleration, jerk and snap in time)."""
    return (c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5])))),
            c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5]))),
            2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5])),
            6 * c[3] + tau * (24 * c[4] + tau * 60 * c[5]))


#: where a planned stop's cart is checked: not at its end, where its speed is 0 (and rounds either
#: way) and the quintic's free snap leaves a step in the cart's acceleration (up to about 5 % of
#: the limit over it) that the sway feedback takes; checking it too made light payloads' stops
#: longer and their walk-back worse (12 kg on 2.0 m after 10 N: 5.8 mm against 2.2)
_CHECKS = tuple(k / 24 for k in range(24))


def cart_flies(v0: float, a0: float, j0: float, T: float, lag_s2: float, accel_max_mps2: float) -> bool:
    """The cart under a payload stopped by stop_plan(v0, a0, j0, T) can fly it: it keeps the
    payload's direction and stays within ``accel_max_mps2``. It is at x = p + (L/g) p_dd (the
    flatness of the pendulum, ``lag_s2`` = L/g): its speed is the payload's plus L/g times the
    payload's jerk, its acceleration the payload's plus L/g times its snap."""
    c, sign = stop_plan(v0, a0, j0, T), (1.0 if v0 >= 0.0 else -1.0)
    k1, k2, k3 = lag_s2 / (T * T), 1.0 / T, lag_s2 / (T * T * T)
    for tau in _CHECKS:
        speed, accel, jerk, snap = plan_at(c, tau)
        if sign * (speed + k1 * jerk) < -1e-3 * abs(v0) or abs(k2 * accel + k3 * snap) > accel_max_mps2:
            return False
    return True


def flyable_stop_time(v0: float, a0: float, j0: float, lo_s: float, hi_s: float, lag_s2: float,
                      accel_max_mps2: float) -> float:
    """The stop time in [lo_s, hi_s]: STOP_MARGIN longer than the shortest the cart can fly
    (cart_flies; bisection, a longer stop asks less of it), hi_s where even that one cannot."""
    lo, hi = lo_s / STOP_MARGIN, hi_s / STOP_MARGIN
    if lo >= hi or not cart_flies(v0, a0, j0, hi, lag_s2, accel_max_mps2):
        return hi_s
    if cart_flies(v0, a0, j0, lo, lag_s2, accel_max_mps2):
        return lo_s
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if cart_flies(v0, a0, j0, mid, lag_s2, accel_max_mps2) else (mid, hi)
    return STOP_MARGIN * hi


class CooperationAdmittance:
    """The operator's force in, the reference the cart controller tracks out."""

    def __init__(self, damping_Nspm: float, brake_decel_mps2: float, stop_time_ratio: float,
                 brake_force_N: float, force_deadband_N: float, dt_s: float, release_time_s: float = 0.0,
                 repush_force_N: float | None = None, release_ratio: float = 0.0, cart_accel_max_mps2: float = 2.0):
        self.damping = damping_Nspm
        self.brake_decel = brake_decel_mps2
        self.stop_time_ratio = stop_time_ratio
        self.cart_accel_max = cart_accel_max_mps2  # the axis's limit, which a stop's plan keeps within
        self.brake_force = brake_force_N
        self.repush_force = brake_force_N if repush_force_N is None else max(repush_force_N, brake_force_N)
        self.force_deadband = force_deadband_N
        self.dt_s = dt_s
        self.release_cycles = round(release_time_s / dt_s)
        self.repush_cycles = self.release_cycles // 4
        self.release_ratio = release_ratio
        self.settle_cycles = 0  # set by the caller: the force observer's settling time after a stop
        #: set by the caller: the time constant (s) the damping force follows the speed with (0: at once)
        self.damping_lag_s = 0.0
        # the last release_time_s of the (fast) force estimate, whose mean the easing-off is judged on
        self._window = [0.0] * max(self.release_cycles, 1)
        self.reset(0.0)

    def reset(self, velocity_mps: float) -> None:
        self.velocity_mps = velocity_mps
        self.damped_mps = velocity_mps  # the speed the damping force is on (the speed, lagged)
        self.accel_mps2 = 0.0
        self.jerk_mps3 = 0.0
        self.snap_mps4 = 0.0
        self._plan: tuple | None = None
        self._t = self._duration = 0.0
        self._released = 0  # periods the force has stayed below brake_force_N
        self._pushing = 0  # periods it has stayed past the re-push threshold
        self._pulling = 0  # periods the faster mean has read a clear pull while a stop is under way
        self._lowest = 0.0  # the lowest |force| since the stop under way began
        self._settling = 0  # periods left at rest after a stop (the force estimate settling), or a push
        self._filled = self._next = 0  # samples in the window (it is judged once full), the next slot
        self._sum = 0.0  # their sum
        self._mean = math.inf
        self._onset = True  # a push's start: the faster mean has not caught up with the first estimate

    def _eased(self, v: float, along: float, release_force_N: float, payload_mps: float) -> bool:
        """Eased off: his force along the motion, on average over release_time_s, below its share
        of what holds the speed (the mean, not every sample: an estimate settling about zero after
        a let-go crosses it either way), unless it is a clear pull on the first estimate
        (``along``: his to steer by). Only at a speed that takes more than brake_force_N to hold
        (below, the estimate's noise past the deadband moves v_a, and a mean of it is no let-go:
        brake_force_N decides there), and while the payload still carries most of that speed: one
        its own lean has braked already, a light one, comes to rest with the admittance as it is.
        A clear pull on the faster estimate's mean is his too (it shows there before the first
        reads it)."""
        # (judged only while moving, on a window begun after the cart did: judged at rest it would
        # be ripe the moment a push takes v_a off zero, a stop at every start)
        if v == 0.0:
            self._restart_window()
        self._mean = self._windowed(release_force_N)
        mean = (1.0 if v >= 0.0 else -1.0) * self._mean
        holding = self.force_deadband + self.damping * abs(v)
        return (self.release_ratio > 0.0 and self.damping * abs(v) > self.brake_force
                and mean < self.release_ratio * holding
                and along > -self.repush_force and mean > -self.repush_force
                and abs(payload_mps) > 0.5 * abs(v))

    def _input(self, force_N: float, release_force_N: float | None) -> float:
        """The force the admittance follows: the first estimate, unless the faster one's mean over
        release_time_s reads less than release_ratio of it (a push that has ended, which the first
        still holds for half a second): then that mean; turned the other way, the mean where it
        is a clear pull (past repush_force_N: his, before the first reads it), else 0."""
        mean = self._mean
        if release_force_N is None or not math.isfinite(mean):
            return force_N
        caught_up = abs(mean) >= self.release_ratio * abs(force_N) and mean * force_N >= 0.0
        if self._onset and caught_up and abs(force_N) >= self.repush_force:
            self._onset = False
        if (self._onset and abs(force_N) >= self.repush_force
                and release_force_N * force_N >= self.release_ratio * force_N * force_N):
            # a push's start (from rest, or again in a stop), which the faster estimate itself
            # reads and its mean (0.2 s behind) has not caught up with yet: on a light payload the
            # first estimate is as fast as that mean, the admittance followed the mean's lag and
            # the cart, leaning to the first estimate, backed away from the payload. Only until
            # the mean first catches up (later, the faster estimate's noise past release_ratio of
            # a push that is ending would be taken as his); below repush_force_N the mean decides,
            # as at rest, where it is the quieter of the two
            return force_N
        if mean * force_N < 0.0:  # turned: a clear pull is his (the first still reads the push), else 0
            return mean if abs(mean) >= self.repush_force else 0.0
        return force_N if abs(mean) >= self.release_ratio * abs(force_N) else mean

    def _past(self, force_N: float, v: float, threshold: float) -> bool:
        """A push past ``threshold``: along the motion while a stop is under way (a pull slows it
        as the stop does), either way otherwise."""
        return ((force_N if v >= 0.0 else -force_N) if self._plan is not None else abs(force_N)) >= threshold

    def _restart_window(self) -> None:
        self._filled = self._next = 0
        self._onset = True
        self._sum = 0.0

    def _windowed(self, force_N: float) -> float:
        """The mean of the force over the last release_time_s (inf until that long has passed)."""
        w, i = self._window, self._next
        self._sum += force_N - (w[i] if self._filled == len(w) else 0.0)
        w[i] = force_N
        self._filled = min(self._filled + 1, len(w))
        self._next = (i + 1) % len(w)
        if self._next == 0:
            self._sum = sum(w)  # (no rounding carried on from one turn to the next)
        return self._sum / len(w) if self._filled == len(w) else math.inf

    def _given_up(self, force_N: float, release_force_N: float | None, v: float) -> tuple[bool, bool]:
        """(a stop under way is given up, by a push again): a push along the motion past the
        threshold held repush_cycles, or a clear pull on the faster estimate's mean held
        release_cycles."""
        if self._plan is not None:
            self._lowest = min(self._lowest, abs(force_N))
        # given up on a clear push: past repush_force_N, and with release_ratio that much above
        # the lowest the estimate has fallen to since the stop began (it began above brake_force_N)
        relative = self.release_ratio > 0.0 and self._plan is not None
        threshold = self.repush_force + (self._lowest if relative else 0.0)
        # a stop is given up only by a push along the motion (a pull slows it as the stop does,
        # and the estimate's noise is as likely the other way), and held for repush_cycles: a
        # single sample past it is as often the cable's vibration as a hand
        # and where there is a faster estimate, it agrees: a push again shows there first, and
        # what the first still reads after a pull has ended (0.5 s of it) is no push
        pushing = self._past(force_N, v, threshold) and (
            release_force_N is None
            or (self._past(release_force_N, v, threshold) and release_force_N * force_N > 0.0))
        self._pushing = self._pushing + 1 if pushing else 0
        repushed = self._pushing > self.repush_cycles
        # (with no stop under way a push is simply not a let-go: released is 0, as repush_force_N is
        # at least brake_force_N and an eased force is no push)
        # or by a clear pull on the faster estimate (a pull to slow down that a let-go was judged in
        # the middle of, the mean passing through the eased band on its way from push to pull: the
        # stop's cart stood under a payload he pulled back, 30 mm walked back)
        along_mean = (1.0 if v >= 0.0 else -1.0) * self._mean if math.isfinite(self._mean) else 0.0
        self._pulling = self._pulling + 1 if self._plan is not None and along_mean <= -self.repush_force else 0
        pulled = self._pulling > self.release_cycles
        given_up = self._plan is not None and (repushed or pulled)
        return given_up, repushed

    @property
    def stopping(self) -> bool:
        return self._plan is not None

    @property
    def settling(self) -> bool:
        """Held at rest after a stop while the force estimate settles (it carries the stop's
        own transient, not a hand)."""
        return self._plan is None and self._settling > 0

    def step(self, force_N: float, mass_kg: float, length_m: float, lo_mps: float, hi_mps: float,
             payload: tuple[float, float, float], release_force_N: float | None = None,
             stop_from=None) -> tuple[float, float]:
        """One period: (v_a, a_a), the payload's reference speed and acceleration for the
        operator's force on a payload of ``mass_kg``. v_a stays inside the speeds the limits
        allow here (walls, speed limit), so it never winds up against them.

        ``payload``: its speed, acceleration and jerk as measured now, where a stop starts
        from (not from the admittance's state, which has run on the late force estimate
        since the operator let go). ``release_force_N``: the same force from a faster
        observer, on which the easing-off is judged (None: ``force_N``). ``stop_from``: a
        function giving the payload's (speed, acceleration, jerk) for a stop to start from,
        called only at a let-go (None: ``payload``)."""
        v, dt = self.velocity_mps, self.dt_s
        along = force_N if v >= 0.0 else -force_N
        eased = self._eased(v, along, force_N if release_force_N is None else release_force_N, payload[0])
        self._released = self._released + 1 if v != 0.0 and abs(force_N) < self.brake_force else 0
        given_up, repushed = self._given_up(force_N, release_force_N, v)
        if given_up and repushed:  # his again: a new let-go must last release_time_s
            self._restart_window()
        halt = False
        if given_up or v == 0.0:
            self._plan = None  # (a stop under way ends only on a clear push: hysteresis)
        elif self._plan is None and self._released > self.release_cycles and abs(v) < REST_SPEED_MPS:
            halt = True  # let go at rest (the force estimate's noise past the deadband): at rest now
        elif self._plan is None and (self._released > self.release_cycles or eased):
            # let go: a stop to rest in the time the pendulum needs
            v0, a0, j0 = payload
            if stop_from is not None:  # his force off it: the payload's state from its own track
                v0, a0, j0 = stop_from()
            shortest, braked = SHORTEST_STOP * math.sqrt(length_m / G), 1.875 * abs(v0) / self.brake_decel
            T = max(self.stop_time_ratio * math.sqrt(length_m / G), braked)
            if v0 * a0 < 0.0:  # braking already (a light payload's lean): no slower than stays one way
                T = max(min(T, MONOTONE_STOP * abs(v0) / abs(a0)), shortest)
            # and no slower than need be: as short as the cart under it can fly (a payload braking
            # already asks less of it; from a steady speed this is T itself)
            T = flyable_stop_time(v0, a0, j0, min(max(shortest, braked), T), T, length_m / G,
                                  STOP_ACCEL_SHARE * self.cart_accel_max)
            self._plan, self._t, self._duration = stop_plan(v0, a0, j0, T), 0.0, T
            self._lowest = abs(force_N)
        self._settling = 0 if repushed else max(self._settling - 1, 0)  # (held at rest, below)
        if self._plan is None and (self._settling or halt):
            v_next = a = jerk = snap = 0.0
        elif self._plan is None:
            w, lag = self.damped_mps, self.damping_lag_s
            a = (deadband(self._input(force_N, release_force_N), self.force_deadband) - self.damping * w) / mass_kg
            v_next = v + a * dt
            if lag > dt and abs(v_next) > abs(w) and v_next * w >= 0.0:
                # the damping through a lean that grows no faster than the cart can build it (as the
                # speed rises; as it falls the lean does, and the cart gains on the payload)
                w_d = (v - w) / lag
                jerk, snap = -self.damping * w_d / mass_kg, -self.damping * (a - w_d) / (lag * mass_kg)
                self.damped_mps = w + w_d * dt
            else:
                jerk, snap = self.damping * a / mass_kg * -1.0, 0.0
                self.damped_mps = v_next
        else:
            self._t += dt
            T, c = self._duration, self._plan
            tau = min(self._t / T, 1.0)
            v_next, a, jerk, snap = plan_at(c, tau)
            a, jerk, snap = a / T, jerk / T ** 2, snap / T ** 3
            if tau >= 1.0:
                v_next = a = jerk = snap = 0.0
                self._plan = None
                self._settling = self.settle_cycles if self.release_ratio > 0.0 else 0
        if v_next > hi_mps or v_next < lo_mps:  # held back by a limit: no acceleration past it
            v_next = min(max(v_next, lo_mps), hi_mps)
            a, jerk, snap = (v_next - v) / dt, 0.0, 0.0
            self._plan = None
            self.damped_mps = v_next
        if self._plan is not None or v_next == 0.0:  # (a stop, at rest: the damping's speed is the speed)
            self.damped_mps = v_next
        self.velocity_mps, self.accel_mps2, self.jerk_mps3, self.snap_mps4 = v_next, a, jerk, snap
        return v_next, a
