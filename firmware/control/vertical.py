"""Float mode: admittance M_v v_dot + B_v v = f_H (SPEC 6, paper Fig. 7-8)."""
from __future__ import annotations

import math

from ..estimation.cable_angle import deadband
from .limits import AxisLimits, limit_velocity


class FloatAdmittance:
    """Operator force in, winch velocity out (positive pays cable out, i.e. lowers).

    The vertical range is a pair of virtual walls on the cable length.
    """

    def __init__(self, virtual_mass_kg: float, virtual_damping_Nspm: float, force_deadband_N: float,
                 limits: AxisLimits, dt_s: float, force_filter_hz: float = 8.0):
        self.mass = virtual_mass_kg
        self.damping = virtual_damping_Nspm
        self.force_deadband = force_deadband_N
        self.limits = limits
        self.dt_s = dt_s
        self.v_up = 0.0
        self.v_cmd = 0.0
        # the force estimate carries the noise of every acceleration term: smooth it a
        # little, well above what a person does with his arms
        self.alpha = 1.0 - math.exp(-2 * math.pi * force_filter_hz * dt_s)
        self.force = 0.0
        #: the last command was held back by a virtual wall (an end of the vertical range)
        self.at_wall = False

    def reset(self, winch_velocity_mps: float = 0.0) -> None:
        self.v_up = -winch_velocity_mps
        self.v_cmd = winch_velocity_mps
        self.force = 0.0

    def step(self, operator_force_N: float, cable_length_m: float) -> float:
        self.force += self.alpha * (operator_force_N - self.force)
        f = deadband(self.force, self.force_deadband)
        self.v_up += self.dt_s * (f - self.damping * self.v_up) / self.mass
        lo, hi = self.limits.wall_speed(cable_length_m, self.dt_s)
        self.at_wall = not lo < -self.v_up < hi and min(abs(lo), abs(hi)) < self.limits.v_max_mps
        v = limit_velocity(-self.v_up, self.v_cmd, cable_length_m, self.limits, self.dt_s)
        self.v_up = -v  # anti-windup against the limits
        self.v_cmd = v
        return v
