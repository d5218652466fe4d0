"""Limits and saturation of one axis (paper Fig. 5): speed, acceleration and
virtual walls that lower the allowed speed near a wall so the axis can always
stop before it: |v| <= sqrt(2 a_max d)."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class AxisLimits:
    v_max_mps: float
    a_max_mps2: float
    lower_m: float  # virtual wall
    upper_m: float  # virtual wall

    def wall_speed(self, position_m: float, dt_s: float) -> tuple[float, float]:
        """(most negative, most positive) speed that can still stop before the walls.

        Besides the braking curve, one period at that speed must not cross the
        wall (the curve alone would let it, by microns, in the last steps).
        """
        to_upper = max(0.0, self.upper_m - position_m)
        to_lower = max(0.0, position_m - self.lower_m)
        return (-min(self.v_max_mps, math.sqrt(2 * self.a_max_mps2 * to_lower), to_lower / dt_s),
                min(self.v_max_mps, math.sqrt(2 * self.a_max_mps2 * to_upper), to_upper / dt_s))


def limit_velocity(v_request_mps: float, v_previous_mps: float, position_m: float,
                   limits: AxisLimits, dt_s: float) -> float:
    """The commanded velocity after acceleration, speed and wall limits.

    The acceleration limit comes first so the command is smooth; the speed and
    wall limits come last, so safety wins when they disagree. A non-finite
    request gives zero.
    """
    if not math.isfinite(v_request_mps):
        v_request_mps = 0.0
    dv = limits.a_max_mps2 * dt_s
    v = min(max(v_request_mps, v_previous_mps - dv), v_previous_mps + dv)
    lo, hi = limits.wall_speed(position_m, dt_s)
    return min(max(v, lo), hi)


def ramp_to_zero(v_previous_mps: float, deceleration_mps2: float, dt_s: float) -> float:
    """One step of a controlled stop."""
    dv = deceleration_mps2 * dt_s
    if abs(v_previous_mps) <= dv:
        return 0.0
    return v_previous_mps - math.copysign(dv, v_previous_mps)


def limit_commands(axes, commands: list[float], dt_s: float) -> bool:
    """The limit phase, the last line of defence: nothing non-finite or beyond an
    axis's speed limit leaves. Records each axis's command and its change per
    period on the axis; True when a command was not finite (it goes out as 0)."""
    non_finite = False
    for ax, v in zip(axes, commands):
        if not math.isfinite(v):
            v = 0.0
            non_finite = True
        v = min(max(v, -ax.velocity_max_mps), ax.velocity_max_mps)
        ax.commanded_accel = (v - ax.commanded) / dt_s
        ax.commanded = v
    return non_finite
