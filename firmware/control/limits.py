"""Limits and saturation of one axis (paper Fig. 5): speed, acceleration and
virtual walls that lower the allowed speed near a wall so the axis can always
stop before it.

The wall curve is the speed from which the stop the firmware really applies
ends at the wall: a ramp at the braking deceleration (the controlled stop's,
never more than the acceleration limit), in whole periods, after the drive's
reaction time at full speed (its velocity loop lags the command, and the
position it reports is a period old). Anything slower than the curve can stop
before the wall by the same ramp the stop uses, so a stop never ends beyond it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class AxisLimits:
    v_max_mps: float
    a_max_mps2: float
    lower_m: float  # virtual wall
    upper_m: float  # virtual wall
    #: the deceleration the wall curve assumes: the controlled stop's (at most a_max)
    brake_mps2: float = math.nan
    #: time the axis still runs at its speed after a command (drive lag, feedback delay)
    reaction_s: float = 0.0

    def __post_init__(self):
        if not self.brake_mps2 == self.brake_mps2:  # NaN: the acceleration limit
            object.__setattr__(self, "brake_mps2", self.a_max_mps2)
        object.__setattr__(self, "brake_mps2", min(self.brake_mps2, self.a_max_mps2))

    def stopping_speed(self, distance_m: float, dt_s: float) -> float:
        """The highest speed that still stops within ``distance_m``: a ramp of
        ``brake * dt`` per period travels v^2 / 2b + v dt / 2, after v * reaction."""
        if distance_m <= 0.0:
            return 0.0
        b = self.brake_mps2
        c = self.reaction_s + 0.5 * dt_s
        return b * (math.sqrt(c * c + 2.0 * distance_m / b) - c)

    def wall_speed(self, position_m: float, dt_s: float) -> tuple[float, float]:
        """(most negative, most positive) speed that can still stop before the walls."""
        return (-min(self.v_max_mps, self.stopping_speed(position_m - self.lower_m, dt_s)),
                min(self.v_max_mps, self.stopping_speed(self.upper_m - position_m, dt_s)))

    def clamp_target(self, target_m: float) -> float:
        """A target position inside the walls."""
        return min(max(target_m, self.lower_m), self.upper_m)


def limit_velocity(v_request_mps: float, v_previous_mps: float, position_m: float,
                   limits: AxisLimits, dt_s: float) -> float:
    """The commanded velocity after acceleration, speed and wall limits.

    The wall limit never asks for more deceleration than the acceleration limit
    (its curve brakes at ``brake <= a_max``), so the acceleration limit can come
    after it and the command never jumps; the speed limit comes last and always
    holds. A non-finite request gives zero.
    """
    if not math.isfinite(v_request_mps):
        v_request_mps = 0.0
    dv = limits.a_max_mps2 * dt_s
    lo, hi = limits.wall_speed(position_m, dt_s)
    v = min(max(v_request_mps, lo), hi)
    v = min(max(v, v_previous_mps - dv), v_previous_mps + dv)
    return min(max(v, -limits.v_max_mps), limits.v_max_mps)


def ramp_to_zero(v_previous_mps: float, deceleration_mps2: float, dt_s: float) -> float:
    """One step of a controlled stop."""
    dv = deceleration_mps2 * dt_s
    if abs(v_previous_mps) <= dv:
        return 0.0
    return v_previous_mps - math.copysign(dv, v_previous_mps)


def stop_step(v_previous_mps: float, deceleration_mps2: float, position_m: float,
              limits: AxisLimits, dt_s: float) -> float:
    """One step of a controlled stop that also keeps to the wall curve (a stop begun
    late, or on a position that jumped, brakes harder, up to the acceleration limit)."""
    v = ramp_to_zero(v_previous_mps, deceleration_mps2, dt_s)
    lo, hi = limits.wall_speed(position_m, dt_s)
    v = min(max(v, lo), hi)
    dv = limits.a_max_mps2 * dt_s
    v = min(max(v, v_previous_mps - dv), v_previous_mps + dv)
    return 0.0 if v * v_previous_mps <= 0.0 else v  # a stop never reverses


def limit_commands(axes, commands: list[float], dt_s: float, enabled: bool) -> bool:
    """The limit phase, the last line of defence: nothing non-finite, beyond an
    axis's speed limit or beyond its acceleration limit leaves while the drives
    are enabled (disabled, they are sent 0). Records each axis's command and its
    change per period on the axis; True when a command was not finite (it is
    treated as a request for 0)."""
    non_finite = False
    for i, (ax, v) in enumerate(zip(axes, commands)):
        if not math.isfinite(v):
            v = 0.0
            non_finite = True
        if enabled:
            dv = ax.acceleration_max_mps2 * dt_s
            v = min(max(v, -ax.velocity_max_mps, ax.commanded - dv), ax.velocity_max_mps, ax.commanded + dv)
            if v != commands[i]:
                ax.follow(v)  # the controller's integrators take the command actually sent
        else:
            v = 0.0
        ax.commanded_accel = (v - ax.commanded) / dt_s
        ax.commanded = v
    return non_finite
