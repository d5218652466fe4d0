"""Cable angle: Hall calibration, encoder homing, cross-check, Kalman fusion,
and the deadband and asymmetric rate limiter of paper eq. 1 and Fig. 3."""
from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from ..units import DEG, G

__all__ = ["DEG", "G", "AngleKalman", "ControlAngle", "DisagreementMonitor", "EncoderHoming",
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
