"""Cable angle: Hall calibration, encoder homing, cross-check, Kalman fusion,
and the deadband and asymmetric rate limiter of paper eq. 1 and Fig. 3."""
from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from ..units import DEG, G

__all__ = ["DEG", "G", "AngleKalman", "ControlAngle", "DisagreementMonitor", "EncoderHoming", "PendulumKalman", "angle_filter",
           "MagnitudeRateLimiter",
           "beta1", "beta1_rate", "deadband", "hall_angle"]


def hall_angle(nominal_rad: float, offset_rad: float, gain: float) -> float:
    """Calibrated Hall angle from the driver's nominal reading."""
    return (nominal_rad - offset_rad) / gain


def beta1(theta1: float, theta2: float) -> float:
    """The paper's beta_1 from the two projected angles: tan b1 = tan t2 cos t1."""
    return math.atan(math.tan(theta2) * math.cos(theta1))


def beta1_rate(theta1: float, theta2: float, theta1_dot: float, theta2_dot: float) -> float:
    """Time derivative of beta_1 (chain rule on tan b1 = tan t2 cos t1)."""
    t = math.tan(theta2) * math.cos(theta1)
    dt = (theta2_dot * math.cos(theta1) / math.cos(theta2) ** 2
          - theta1_dot * math.tan(theta2) * math.sin(theta1))
    return dt / (1.0 + t * t)


def deadband(theta_in: float, width: float) -> float:
    """eq. 1: zero inside +-width, shifted towards zero by width outside."""
    if theta_in > width:
        return theta_in - width
    if theta_in < -width:
        return theta_in + width
    return 0.0


class MagnitudeRateLimiter:
    """Rate limiter on |x| with a slow rise and a fast fall, sign put back (Fig. 3).

    Small fast oscillations never build up the magnitude, while a return
    towards zero is almost immediate, so there is no low-pass phase lag.
    """

    def __init__(self, rise_per_s: float, fall_per_s: float):
        self.rise_per_s = rise_per_s
        self.fall_per_s = fall_per_s
        self.magnitude = 0.0

    def reset(self, value: float = 0.0) -> None:
        self.magnitude = abs(value)

    def step(self, x: float, dt_s: float) -> float:
        target = abs(x)
        if target > self.magnitude:
            self.magnitude = min(target, self.magnitude + self.rise_per_s * dt_s)
        else:
            self.magnitude = max(target, self.magnitude - self.fall_per_s * dt_s)
        return math.copysign(self.magnitude, x) if x != 0.0 else 0.0


class ControlAngle:
    """The angle the horizontal controller sees, for one axis.

    eq. 1 and Fig. 3: deadband, then the magnitude rate limiter, robust to an
    angle offset and to small fast cable vibration. A plain deadband leaves
    sway smaller than itself undamped (the pendulum has almost no damping of
    its own), so with ``sway_path`` the angle is used high-passed instead: the
    controller works on the angle less a zero that follows it slowly while it
    is inside the deadband and holds while the operator pushes past it. Sway is
    damped to the end, a constant offset is learned instead of making the cart
    creep, and the end of a push does not leave a step behind (which made the
    cart creep back after a release). The result goes through the rate
    limiter, which passes the pendulum's slow swing and stops the fast vibration.
    """

    def __init__(self, deadband_rad: float, rise_radps: float, fall_radps: float, sway_path: bool,
                 highpass_hz: float, dt_s: float):
        self.width = deadband_rad
        self.limiter = MagnitudeRateLimiter(rise_radps, fall_radps)
        self.sway_path = sway_path
        self.tau_s = 1.0 / (2 * math.pi * highpass_hz)
        self.dt_s = dt_s
        #: the zero the controller trusts, learned inside the deadband (None until the first angle)
        self.zero_rad: float | None = None

    def step(self, theta_rad: float) -> float:
        dt = self.dt_s
        if not self.sway_path:
            return self.limiter.step(deadband(theta_rad, self.width), dt)
        zero = self.zero_rad
        if zero is None:  # first angle after homing: an offset is not a step
            zero = min(max(theta_rad, -self.width), self.width)
        if abs(theta_rad) <= self.width:
            zero += (theta_rad - zero) * dt / (self.tau_s + dt)
        self.zero_rad = zero
        return self.limiter.step(theta_rad - zero, dt)


class SwingAmplitude:
    """How far the payload swings about where it hangs (m), from the cable's angle: the angle less
    its mean over about a pendulum's period (a lean is no swing), low-passed against the cable's
    vibration and the sensors' noise (two first-order sections of ``corner_hz``), and its
    amplitude from that angle and its rate, sqrt(theta^2 + (theta'/w)^2) L, divided by the
    low-pass's gain at the pendulum's w. (From the angle and the observer's rate it read 0-30 mm
    on a still 10 kg on 2.8 m, the rate carrying the vibration; this reads 0.2-1 mm there, and
    0.1-4.6 mm at rest on 10-45 kg on 0.8-2.8 m.) O(1) a period."""

    def __init__(self, corner_hz: float, dt_s: float):
        self.w_c = 2.0 * math.pi * corner_hz
        self._alpha = 1.0 - math.exp(-self.w_c * dt_s)
        self.dt_s = dt_s
        self.reset()

    def reset(self) -> None:
        self._mean: float | None = None
        self._lp = [0.0, 0.0]
        self._prev = 0.0
        self._length_m = -1.0
        self.amplitude_m = 0.0

    def _set_length(self, length_m: float) -> None:
        """The pendulum's w for the length, and what follows from it (only when it changes)."""
        L = max(length_m, 0.1)
        self._length_m = length_m
        w = math.sqrt(G / L)
        self._inv_w = 1.0 / w
        self._mean_alpha = self.dt_s * w / (2.0 * math.pi)  # a mean over about a period
        self._scale = L * (1.0 + (w / self.w_c) ** 2)  # L over the low-pass's gain at w

    def step(self, theta_rad: float, length_m: float) -> float:
        if abs(length_m - self._length_m) > 1e-3:
            self._set_length(length_m)
        if self._mean is None:
            self._mean = theta_rad
        self._mean += (theta_rad - self._mean) * self._mean_alpha
        lp, a = self._lp, self._alpha
        lp[0] += a * (theta_rad - self._mean - lp[0])
        lp[1] += a * (lp[0] - lp[1])
        # its rate, of the same low-passed angle (one more low-pass on the rate alone put it behind
        # the angle: a 50 mm swing read 32-57 mm)
        rate = (lp[1] - self._prev) / self.dt_s
        self._prev = lp[1]
        self.amplitude_m = self._scale * math.hypot(lp[1], rate * self._inv_w)
        return self.amplitude_m


class EncoderHoming:
    """Zero of an incremental encoder from the Hall average while the cable is still."""

    def __init__(self, cycles: int, max_motion_rad: float):
        self.cycles = cycles
        self.max_motion_rad = max_motion_rad
        self.reset()

    def reset(self) -> None:
        self._sum = 0.0
        self._n = 0
        self._enc_min = math.inf
        self._enc_max = -math.inf
        self.zero_rad: float | None = None

    @property
    def done(self) -> bool:
        return self.zero_rad is not None

    def add(self, encoder_rad: float, hall_rad: float) -> None:
        if self.done:
            return
        self._enc_min = min(self._enc_min, encoder_rad)
        self._enc_max = max(self._enc_max, encoder_rad)
        if self._enc_max - self._enc_min > self.max_motion_rad:
            self.reset()  # the cable moved: start again
            return
        self._sum += hall_rad - encoder_rad
        self._n += 1
        if self._n >= self.cycles:
            self.zero_rad = self._sum / self._n

    def track(self, encoder_rad: float, hall_rad: float, alpha: float, limit_rad: float) -> None:
        """After homing, the zero follows the Hall: a first-order low-pass of the Hall less the
        zeroed encoder (``alpha``: its gain a period), each sample clipped to +-``limit_rad`` (the
        disagreement a fault is; clipped, not dropped, so a noisy Hall pulls it both ways alike)."""
        if self.zero_rad is None or alpha <= 0.0:
            return
        error = hall_rad - (encoder_rad + self.zero_rad)
        self.zero_rad += alpha * min(max(error, -limit_rad), limit_rad)


class DisagreementMonitor:
    """True once |a - b| has stayed above a limit for a given number of cycles."""

    def __init__(self, limit: float, cycles: int):
        self.limit = limit
        self.cycles = max(1, cycles)
        self.count = 0

    def step(self, a: float, b: float) -> bool:
        self.count = self.count + 1 if abs(a - b) > self.limit else 0
        return self.count >= self.cycles


def _inverse_2x2(s: np.ndarray) -> np.ndarray:
    """Closed-form inverse of the 2x2 innovation covariance (numpy's general inverse
    costs more than the rest of the update)."""
    a, b, c, d = s.ravel().tolist()  # Python floats: the same values, cheaper arithmetic
    det = a * d - b * c
    return np.array([[d / det, -b / det], [-c / det, a / det]])


class AngleKalman:
    """Encoder + Hall fusion for one axis (filterpy), with either process model.

    ``pendulum``: state [theta, theta_dot], the linearised cable driven by the
    cart acceleration u: theta_dd = -(g theta + u) / L (eq. 8), discretised
    exactly for the current length. ``kinematic3``: state [theta, theta_dot,
    theta_dd] with white jerk (constant-jerk kinematics, Belanger et al.).
    """

    def __init__(self, model: str, dt_s: float, encoder_sigma_rad: float, hall_sigma_rad: float,
                 accel_noise: float, jerk_noise: float, length_m: float):
        self.model = model
        self.dt_s = dt_s
        dim = 2 if model == "pendulum" else 3
        kf = KalmanFilter(dim_x=dim, dim_z=2, dim_u=1 if model == "pendulum" else 0)
        kf.H = np.zeros((2, dim))
        kf.H[0, 0] = kf.H[1, 0] = 1.0
        kf.R = np.diag([encoder_sigma_rad ** 2, hall_sigma_rad ** 2])
        kf.P = np.diag([hall_sigma_rad ** 2, 0.05 ** 2] + ([1.0] if dim == 3 else []))
        if model == "pendulum":
            self._accel_noise = accel_noise
            kf.Q = Q_discrete_white_noise(dim=2, dt=dt_s, var=accel_noise ** 2)
        else:
            kf.F = np.array([[1.0, dt_s, 0.5 * dt_s ** 2], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
            kf.Q = Q_discrete_white_noise(dim=3, dt=dt_s, var=jerk_noise ** 2)
        kf.inv = _inverse_2x2
        self.kf = kf
        self._length_m = -1.0
        self._z = np.zeros((2, 1))
        self.set_length(length_m)
        self.nis = 0.0

    def set_length(self, length_m: float) -> None:
        """Rediscretise the pendulum model when the cable length has changed."""
        if self.model != "pendulum" or abs(length_m - self._length_m) < 1e-3:
            return
        self._length_m = length_m
        w = math.sqrt(G / length_m)
        c, s = math.cos(w * self.dt_s), math.sin(w * self.dt_s)
        self.kf.F = np.array([[c, s / w], [-w * s, c]])
        self.kf.B = np.array([[-(1.0 - c) / (w * w * length_m)], [-s / (w * length_m)]])

    def initialise(self, theta_rad: float) -> None:
        self.kf.x[:] = 0.0
        self.kf.x[0, 0] = theta_rad

    def step(self, encoder_rad: float | None, hall_rad: float | None, cart_accel_mps2: float,
             length_m: float) -> None:
        """One cycle: predict with the model, update with what was measured."""
        kf = self.kf
        if self.model == "pendulum":
            self.set_length(length_m)
            kf.predict(u=cart_accel_mps2)
        else:
            kf.predict()
        if encoder_rad is None:
            return
        self._z[0, 0] = encoder_rad
        self._z[1, 0] = hall_rad
        kf.update(self._z)
        y = kf.y
        self.nis = float((y.T @ kf.SI @ y)[0, 0])  # innovation test ratio (2 dof)

    @property
    def angle_rad(self) -> float:
        return float(self.kf.x[0, 0])

    @property
    def rate_radps(self) -> float:
        return float(self.kf.x[1, 0])


class PendulumKalman:
    """The ``pendulum`` model of AngleKalman in scalar arithmetic: the cycle's fast path.

    The same filter step for step (predict x = F x + B u, P = F P F' + Q; update with
    both measurements of theta, Joseph form), written out for two states and two
    measurements of the first, where filterpy's general matrices cost more than the
    rest of the cycle. AngleKalman stays the reference: a test runs both on the same
    inputs and they agree to rounding.
    """

    model = "pendulum"

    def __init__(self, dt_s: float, encoder_sigma_rad: float, hall_sigma_rad: float, accel_noise: float,
                 length_m: float):
        self.dt_s = dt_s
        self.r0, self.r1 = encoder_sigma_rad ** 2, hall_sigma_rad ** 2
        q = Q_discrete_white_noise(dim=2, dt=dt_s, var=accel_noise ** 2)
        self.q00, self.q01, self.q10, self.q11 = (float(v) for v in q.ravel())
        self.x0 = self.x1 = 0.0
        self.p00, self.p01, self.p10, self.p11 = hall_sigma_rad ** 2, 0.0, 0.0, 0.05 ** 2
        self._length_m = -1.0
        self.set_length(length_m)
        self.nis = 0.0

    def set_length(self, length_m: float) -> None:
        """Rediscretise the model when the cable length has changed."""
        if abs(length_m - self._length_m) < 1e-3:
            return
        self._length_m = length_m
        w = math.sqrt(G / length_m)
        c, s = math.cos(w * self.dt_s), math.sin(w * self.dt_s)
        self.f00, self.f01, self.f10, self.f11 = c, s / w, -w * s, c
        self.b0, self.b1 = -(1.0 - c) / (w * w * length_m), -s / (w * length_m)

    def initialise(self, theta_rad: float) -> None:
        self.x0, self.x1 = theta_rad, 0.0

    def step(self, encoder_rad: float | None, hall_rad: float | None, cart_accel_mps2: float,
             length_m: float) -> None:
        """One cycle: predict with the model, update with what was measured."""
        self.set_length(length_m)
        f00, f01, f10, f11 = self.f00, self.f01, self.f10, self.f11
        x0, x1, u = self.x0, self.x1, cart_accel_mps2
        x0, x1 = f00 * x0 + f01 * x1 + self.b0 * u, f10 * x0 + f11 * x1 + self.b1 * u
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        a00, a01 = f00 * p00 + f01 * p10, f00 * p01 + f01 * p11  # F P
        a10, a11 = f10 * p00 + f11 * p10, f10 * p01 + f11 * p11
        p00, p01 = a00 * f00 + a01 * f01 + self.q00, a00 * f10 + a01 * f11 + self.q01  # (F P) F' + Q
        p10, p11 = a10 * f00 + a11 * f01 + self.q10, a10 * f10 + a11 * f11 + self.q11
        if encoder_rad is not None:
            y0, y1 = encoder_rad - x0, hall_rad - x0
            # S = H P H' + R with both rows of H = [1 0]; its inverse in closed form
            s00, s11 = p00 + self.r0, p00 + self.r1
            det = s00 * s11 - p00 * p00
            i00, i01, i11 = s11 / det, -p00 / det, s00 / det
            # K = P H' S^-1: every column of P H' is P's first column
            k00, k01 = p00 * (i00 + i01), p00 * (i01 + i11)
            k10, k11 = p10 * (i00 + i01), p10 * (i01 + i11)
            x0, x1 = x0 + k00 * y0 + k01 * y1, x1 + k10 * y0 + k11 * y1
            # Joseph form: (I - K H) P (I - K H)' + K R K'
            h0, h1 = 1.0 - (k00 + k01), -(k10 + k11)  # I - K H = [[h0, 0], [h1, 1]]
            b00, b01 = h0 * p00, h0 * p01
            b10, b11 = h1 * p00 + p10, h1 * p01 + p11
            r0, r1 = self.r0, self.r1
            p00, p01 = b00 * h0 + k00 * k00 * r0 + k01 * k01 * r1, b00 * h1 + b01 + k00 * k10 * r0 + k01 * k11 * r1
            p10, p11 = b10 * h0 + k10 * k00 * r0 + k11 * k01 * r1, b10 * h1 + b11 + k10 * k10 * r0 + k11 * k11 * r1
            self.nis = y0 * (i00 * y0 + i01 * y1) + y1 * (i01 * y0 + i11 * y1)  # innovation test ratio
        self.x0, self.x1 = x0, x1
        self.p00, self.p01, self.p10, self.p11 = p00, p01, p10, p11

    @property
    def angle_rad(self) -> float:
        return self.x0

    @property
    def rate_radps(self) -> float:
        return self.x1


def angle_filter(model: str, dt_s: float, encoder_sigma_rad: float, hall_sigma_rad: float,
                 accel_noise: float, jerk_noise: float, length_m: float):
    """The Kalman filter of one axis: the scalar pendulum filter, or filterpy's for kinematic3."""
    if model == "pendulum":
        return PendulumKalman(dt_s, encoder_sigma_rad, hall_sigma_rad, accel_noise, length_m)
    return AngleKalman(model, dt_s, encoder_sigma_rad, hall_sigma_rad, accel_noise, jerk_noise, length_m)
