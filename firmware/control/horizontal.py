"""Horizontal control of one axis: main controller, cart controller, limits.

Backstepping in two layers (paper section IV): the main controller turns the
state [x, x_dot, theta, theta_dot] into a demanded cart acceleration; the cart
controller integrates it by zero-order hold into a desired velocity and
position (eq. 15-16) and commands v = v_d + k_p (x_d - x). Switching between
cooperation and autonomous blends the two laws' accelerations over a short
time, so neither the commanded velocity nor the acceleration jumps.
"""
from __future__ import annotations

import math

from .gains import Gains
from .limits import AxisLimits, limit_velocity
from .shaping import ReferenceShaper

COOPERATION = "cooperation"
AUTONOMOUS = "autonomous"
BLEND_TIME_S = 0.3
#: the acceleration a law left is blended out from, where it cannot be evaluated any more: its
#: mean over about the blend's time (a first-order low-pass of this time constant, s), not its
#: last sample (on 10 kg at 2.8 m at rest the cooperation law asks +-1 m/s^2 rms at the cable
#: vibration's 9 Hz, 0.2 between 3 and 8 Hz, 0.007 below 1 Hz) ...
BLEND_FROM_TAU_S = BLEND_TIME_S
#: ... which the last sample decays to with this time constant (s): no step of the acceleration
#: at the switch (a sway being damped changes it by 0.3 m/s^2 within 0.3 s), and of a jitter's
#: sample at most this many times it of speed (10 mm/s from 1 m/s^2)
BLEND_SAMPLE_TAU_S = 0.01


class AxisController:
    def __init__(self, limits: AxisLimits, dt_s: float, position_gain_per_s: float,
                 reference_tau_s: float, shaper: str = "none", longest_length_m: float = 3.5,
                 baseline_lowpass_hz: float = 0.0):
        self.limits = limits
        self.shaper = ReferenceShaper(shaper, dt_s, longest_length_m)
        self._lowpassed_m = 0.0
        # the baseline's two-pole low-pass on the angle
        self.baseline_alpha = (1.0 - math.exp(-2 * math.pi * baseline_lowpass_hz * dt_s)
                               if baseline_lowpass_hz > 0 else 1.0)
        self._baseline_lp = [0.0, 0.0]
        self.dt_s = dt_s
        self.k_p = position_gain_per_s
        self.ref_alpha = 1.0 if reference_tau_s <= 0 else 1.0 - math.exp(-dt_s / reference_tau_s)
        self.intent_mps = 0.0
        self.feedforward_mps2 = 0.0
        self._v_prev_cmd = 0.0
        self.law: str | None = None
        self._law_from: str | None = None
        self._u_from = 0.0
        self._u_sample = 0.0  # the last sample's difference from the mean, decaying in the blend
        self._sample_decay = math.exp(-dt_s / BLEND_SAMPLE_TAU_S)
        self._a_mean = 0.0
        self._a_mean_alpha = dt_s / (BLEND_FROM_TAU_S + dt_s)
        self._blend = 1.0
        self.reference_m = 0.0
        self.reference_mps = 0.0
        self._target_m = 0.0  # the target the autonomous law last ran to
        self.reset(0.0, 0.0)

    def reset(self, position_m: float, velocity_mps: float) -> None:
        """Take over from the current state (entering an active mode, after a stop)."""
        self.x_d = position_m
        self.v_d = velocity_mps
        self.a_d = self._a_mean = 0.0
        self.v_cmd = velocity_mps
        self.reference_m = position_m
        self.reference_mps = 0.0
        self._lowpassed_m = position_m
        self.shaper.reset(position_m)
        self._baseline_lp = [0.0, 0.0]
        self.law = None
        self._blend = 1.0

    def hold(self, position_m: float, v_cmd_mps: float) -> None:
        """Follow a command made elsewhere (stop ramp): integrators track it."""
        self.x_d = position_m
        self.v_d = v_cmd_mps
        self.v_cmd = v_cmd_mps
        self.a_d = self._a_mean = 0.0
        self.reference_m = position_m
        self.reference_mps = 0.0
        self._lowpassed_m = position_m
        self.shaper.reset(position_m)
        self.law = None

    def _law_accel(self, law: str, coop: Gains, auto: Gains, theta: float, theta_dot: float,
                   x: float, v: float) -> float:
        if law == AUTONOMOUS:
            return auto.acceleration(self.reference_m - x, v, theta, theta_dot)
        # cooperation: the cart speed is pulled towards the operator's intent, not to zero
        return self.feedforward_mps2 + coop.acceleration(0.0, v - self.intent_mps, theta, theta_dot)

    def step(self, law: str, coop: Gains, auto: Gains, theta_rad: float, theta_dot_radps: float,
             position_m: float, velocity_mps: float, target_m: float, length_m: float = 1.25,
             intent_mps: float = 0.0, feedforward_mps2: float = 0.0,
             autonomous_angle: tuple[float, float] | None = None) -> float:
        """One cycle of the adaptive controller; returns the limited velocity command.

        ``intent_mps``: in cooperation, the speed the operator asks for (0 in the
        paper's law, where the cart speed is damped towards zero), and
        ``feedforward_mps2`` its acceleration. ``autonomous_angle``: the angle and rate the
        autonomous law sees, where the law given sees others (the law by intent; the paper's
        sees the same): while autonomous is blended out it is still evaluated, on them."""
        self.intent_mps = intent_mps
        self.feedforward_mps2 = feedforward_mps2
        if self.law is None:
            self.law, self._blend = law, 1.0
        elif law != self.law:
            self._law_from, self.law, self._blend, self._u_from = self.law, law, 0.0, self._a_mean
            self._u_sample = self.a_d - self._a_mean
        if law == AUTONOMOUS or (self._blend < 1.0 and self._law_from == AUTONOMOUS):
            # (the autonomous law is still blended out on its own reference)
            if law == AUTONOMOUS:
                self._target_m = target_m
            # (blended out, to the target it had: the pendant's, or a hold's the caller ran it to)
            self._lowpassed_m += self.ref_alpha * (self._target_m - self._lowpassed_m)
            reference = self.shaper.step(self._lowpassed_m, length_m)
            self.reference_mps, self.reference_m = (reference - self.reference_m) / self.dt_s, reference
        else:
            self.reference_m = position_m  # ready for a bumpless start of autonomous
            self.reference_mps = 0.0
            self._lowpassed_m = position_m
            self.shaper.reset(position_m)
        u = self._law_accel(self.law, coop, auto, theta_rad, theta_dot_radps, position_m, velocity_mps)
        if self._blend < 1.0:
            self._blend = min(1.0, self._blend + self.dt_s / BLEND_TIME_S)
            if self._law_from == AUTONOMOUS:
                # the autonomous law blended out on its own reference and angles: held at the
                # one acceleration it last asked for, a cart at rest that jitters with the cable's
                # vibration (+-0.8 m/s^2 from one period to the next) kept one sample of it for
                # the blend, 0.13 m/s of speed nobody asked for at the hand-off to cooperation
                # (30 kg on 1.3 m: 15 mm)
                angle = autonomous_angle or (theta_rad, theta_dot_radps)
                u_from = self._law_accel(AUTONOMOUS, coop, auto, *angle, position_m, velocity_mps)
            else:
                # the law left is not evaluated on the new law's inputs (the two see different
                # angles, and cooperation's admittance is gone): the blend starts from the
                # acceleration it last asked for and goes on from its mean of late (held at the
                # last sample, a jitter of about 1 m/s^2 at rest on a light payload, it moved the
                # cart 11-12 mm and the payload 5-8 mm as autonomous took over from cooperation
                # on 10 kg at 2.8 m)
                self._u_sample *= self._sample_decay
                u_from = self._u_from + self._u_sample
            u = (1.0 - self._blend) * u_from + self._blend * u
        a_max = self.limits.a_max_mps2
        a_d = min(max(u, -a_max), a_max) if math.isfinite(u) else 0.0
        dt = self.dt_s
        self.x_d += self.v_d * dt + 0.5 * a_d * dt * dt  # eq. 16
        self.v_d += a_d * dt                              # eq. 15
        self.a_d = a_d
        self._a_mean += self._a_mean_alpha * (a_d - self._a_mean)
        self._v_prev_cmd = self.v_cmd
        return self._command(self.v_d + self.k_p * (self.x_d - position_m), position_m)

    def hold_command(self, v_request_mps: float, position_m: float) -> float:
        """Replace this period's command by ``v_request_mps`` (limited as any command), the
        integrators following it."""
        v = limit_velocity(v_request_mps, self._v_prev_cmd, position_m, self.limits, self.dt_s)
        self.v_d, self.x_d, self.v_cmd = v, position_m, v
        return v

    def step_fixed_gain(self, gain_mps_per_rad: float, theta_rad: float, position_m: float) -> float:
        """The literature's baseline: velocity proportional to the cable angle, the
        angle low-passed against cable vibration (the lag that costs it damping on
        short cables)."""
        lp, a = self._baseline_lp, self.baseline_alpha
        lp[0] += a * (theta_rad - lp[0])
        lp[1] += a * (lp[0] - lp[1])
        v = self._command(gain_mps_per_rad * lp[1], position_m)
        self.x_d, self.v_d = position_m, v
        return v

    def _command(self, v_request: float, position_m: float) -> float:
        v = limit_velocity(v_request, self.v_cmd, position_m, self.limits, self.dt_s)
        if abs(v - v_request) > 1e-9:
            # limited: keep the integrators from winding up against the limit
            self.v_d = v
            self.x_d = position_m
        self.v_cmd = v
        return v
