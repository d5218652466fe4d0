"""Gains of the main controller from the cable length (paper section IV, SPEC 5).

Control law on the simplified model theta_dd = -(g theta + u) / L:
u = K_x (x_r - x) - K_v x_dot + K_theta theta + K_theta_p theta_dot, whose
closed loop has the characteristic polynomial (times L)
L s^4 + (K_theta_p + K_v L) s^3 + (g + K_theta + K_x L) s^2 + K_v g s + K_x g.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..units import G


@dataclass(frozen=True, slots=True)
class Gains:
    k_x: float        # 1/s^2
    k_v: float        # 1/s
    k_theta: float    # m/s^2 per rad
    k_theta_p: float  # m/s per rad

    def acceleration(self, position_error_m: float, velocity_mps: float, theta_rad: float,
                     theta_dot_radps: float) -> float:
        """Demanded cart acceleration u (eq. 12-14, x_r_dot = theta_r = 0)."""
        return (self.k_x * position_error_m - self.k_v * velocity_mps
                + self.k_theta * theta_rad + self.k_theta_p * theta_dot_radps)


def pendulum_omega(length_m: float) -> float:
    return math.sqrt(G / length_m)


def cooperation_gains(length_m: float, zeta: float, omega_ratio: float,
                      use_angle_rate: bool = False) -> Gains:
    """Poles at (s + p1)(s^2 + 2 zeta w s + w^2), w = omega_ratio sqrt(g/L) (eq. 20-21).

    Without K_theta_p, p1 follows from the other two (eq. 21, needs w > sqrt(g/L)).
    With it, the cubic L s^3 + (K_theta_p + K_v L) s^2 + (g + K_theta) s + K_v g
    is placed entirely, with p1 = w.
    """
    w = omega_ratio * pendulum_omega(length_m)
    L = length_m
    if not use_angle_rate:
        p1 = 2 * G * zeta * w / (w * w * L - G)
        k_v = p1 * w * w * L / G
        k_theta = (w * w - G / L + 2 * zeta * w * p1) * L
        return Gains(0.0, k_v, k_theta, 0.0)
    p1 = w
    # s^3 + (Ktp/L + Kv) s^2 + ((g + Kt)/L) s + Kv g/L = (s+p1)(s^2+2 zeta w s+w^2)
    k_v = p1 * w * w * L / G
    k_theta = (w * w + 2 * zeta * w * p1) * L - G
    k_theta_p = (2 * zeta * w + p1 - k_v) * L
    return Gains(0.0, k_v, k_theta, k_theta_p)


def autonomous_gains(length_m: float, zeta: float, omega_ratio: float) -> Gains:
    """Poles at (s + p1)^2 (s^2 + 2 zeta w s + w^2) with p1 = w (eq. 25-26)."""
    w = omega_ratio * pendulum_omega(length_m)
    p1 = w
    L = length_m
    k_x = w * w * p1 * p1 * L / G
    k_v = 2 * w * p1 * L * (w + zeta * p1) / G
    k_theta = (w * w + 4 * zeta * w * p1 + p1 * p1 - k_x - G / L) * L
    k_theta_p = (2 * zeta * w + 2 * p1 - k_v) * L
    return Gains(k_x, k_v, k_theta, k_theta_p)


def baseline_gain(tuned_length_m: float, zeta: float) -> float:
    """Fixed-gain method of the literature (paper ref. [6]): v = K theta, in m/s per rad.

    With v = K theta the pendulum sees theta_dd = -(g theta + K theta_dot) / L,
    damping zeta = K / (2 sqrt(g L)): tuned once for one length, it is too
    lightly or too heavily damped at others.
    """
    return 2 * zeta * math.sqrt(G * tuned_length_m)


def closed_loop_poles(gains: Gains, length_m: float):
    """Eigenvalues of the linear model with these gains (for tests and reports)."""
    import numpy as np

    L = length_m
    a = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, -G / L, 0]], dtype=float)
    b = np.array([[0], [1], [0], [-1 / L]], dtype=float)
    k = np.array([[gains.k_x, gains.k_v, -gains.k_theta, -gains.k_theta_p]])  # u = -k x
    return np.linalg.eigvals(a - b @ k)
