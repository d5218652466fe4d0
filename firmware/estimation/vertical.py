"""Payload axial acceleration, operator force and mass (paper section V, SPEC 6).

Axial specific force at distance d along the cable from the pivot:
a(d) = l_dd - d |e_dot|^2 - g cos(phi) + e . c_dd, about -g at rest. The load
cell reads T = -m a(L_p) - f_H, f_H being the operator's force along the cable,
positive when lifting.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..units import G


@dataclass(frozen=True, slots=True)
class AxialTerms:
    """The four terms of eq. 30 at the accelerometer, each in m/s^2."""

    e1_length: float       # l_dd
    e2_centripetal: float  # -L_a |e_dot|^2
    e3_gravity: float      # -g cos(phi)
    e4_cart: float         # e . c_dd


def axial_terms(theta1: float, beta: float, theta1_dot: float, beta_dot: float,
                length_accel_mps2: float, cart_ax_mps2: float, cart_ay_mps2: float,
                distance_m: float) -> AxialTerms:
    """eq. 27/30: the individual method's terms at ``distance_m`` from the pivot."""
    cb = math.cos(beta)
    e_dot_sq = beta_dot * beta_dot + theta1_dot * theta1_dot * cb * cb
    return AxialTerms(
        e1_length=length_accel_mps2,
        e2_centripetal=-distance_m * e_dot_sq,
        e3_gravity=-G * cb * math.cos(theta1),
        e4_cart=cart_ax_mps2 * cb * math.sin(theta1) + cart_ay_mps2 * math.sin(beta),
    )


def reconcile(values: Sequence[float], sigmas: Sequence[float],
              coefficients: Sequence[float]) -> list[float]:
    """Linear data reconciliation under one constraint sum(a_i x_i) = 0.

    Minimises sum((x_i - v_i)^2 / s_i^2); closed form
    x = v - S a (a S a^T)^-1 a v with S = diag(s^2) (eq. 29-31, ref. [34]).
    """
    residual = sum(a * v for a, v in zip(coefficients, values))
    weight = sum(a * a * s * s for a, s in zip(coefficients, sigmas))
    return [v - s * s * a * residual / weight for v, s, a in zip(values, sigmas, coefficients)]


FUSION_CONSTRAINT = (1.0, 1.0, 1.0, 1.0, -1.0)  # E1 + E2 + E3 + E4 - E5 = 0


def payload_acceleration(method: str, terms: AxialTerms, accel_axial_mps2: float,
                         accel_distance_m: float, payload_length_m: float,
                         sigmas: Sequence[float]) -> float:
    """a(L_p) by the accelerometer, individual or fusion method."""
    ratio = payload_length_m / accel_distance_m
    if method == "accelerometer":
        return accel_axial_mps2
    if method == "individual":
        return terms.e1_length + terms.e2_centripetal * ratio + terms.e3_gravity + terms.e4_cart
    e1, e2, e3, e4, _ = reconcile(
        (terms.e1_length, terms.e2_centripetal, terms.e3_gravity, terms.e4_cart, accel_axial_mps2),
        sigmas, FUSION_CONSTRAINT)
    return e1 + e2 * ratio + e3 + e4  # eq. 31


def operator_force(tension_N: float, mass_kg: float, payload_accel_mps2: float) -> float:
    """eq. 32 in our signs: f_H = -m a(L_p) - T, positive when the operator lifts."""
    return -mass_kg * payload_accel_mps2 - tension_N


class MassEstimator:
    """Recursive least squares with forgetting on T = m (-a) (eq. 33)."""

    def __init__(self, forgetting: float, initial_variance_kg2: float):
        self.forgetting = forgetting
        self.initial_variance = initial_variance_kg2
        self.reset()

    def reset(self) -> None:
        self.mass_kg = 0.0
        self.variance_kg2 = self.initial_variance
        self.updates = 0

    def update(self, tension_N: float, payload_accel_mps2: float) -> float:
        phi = -payload_accel_mps2
        p = self.variance_kg2
        gain = p * phi / (self.forgetting + phi * phi * p)
        self.mass_kg += gain * (tension_N - phi * self.mass_kg)
        self.variance_kg2 = (p - gain * phi * p) / self.forgetting
        self.updates += 1
        return self.mass_kg
