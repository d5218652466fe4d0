"""The operator: scripted forces on the payload and a simple human model.

``impulse`` and ``steady`` apply a fixed force for their duration. ``hold_speed``
is a person pushing to hold a payload speed: force proportional to the speed
error he perceived a reaction delay ago, plus (``integral_gain_Nspm_per_s``)
its integral, so that he does reach the speed, up to what he is willing to
push; when it ends he lets go.
"""
from __future__ import annotations

from collections import deque

from .scenario import OperatorAction


class Operator:
    def __init__(self, actions: tuple[OperatorAction, ...], dt_s: float):
        self.actions = actions
        self.dt_s = dt_s
        delay = max((a.delay_s for a in actions if a.kind == "hold_speed"), default=0.0)
        self._seen: deque = deque(maxlen=max(1, round(delay / dt_s)) + 1)
        self._integral = [[0.0, 0.0, 0.0] for _ in actions]  # per action, m of speed error

    def force(self, t_s: float, payload_velocity: tuple[float, float, float]) -> tuple[float, float, float]:
        """Force on the payload (N, world frame) at time t."""
        self._seen.append(payload_velocity)
        fx = fy = fz = 0.0
        for n, a in enumerate(self.actions):
            if not a.start_s <= t_s < a.start_s + a.duration_s:
                continue
            if a.kind in ("impulse", "steady"):
                fx, fy, fz = fx + a.force_x_N, fy + a.force_y_N, fz + a.force_z_N
                continue
            lag = min(len(self._seen) - 1, round(a.delay_s / self.dt_s))
            vx, vy, vz = self._seen[-1 - lag]
            # the person controls the axes he was asked to hold a speed on (non-zero
            # targets) and leaves the others alone
            integral = self._integral[n]
            errors = [target - v if target else 0.0
                      for target, v in ((a.speed_x_mps, vx), (a.speed_y_mps, vy), (a.speed_z_mps, vz))]
            push = [a.gain_Nspm * e + a.integral_gain_Nspm_per_s * i for e, i in zip(errors, integral)]
            norm = sum(p * p for p in push) ** 0.5
            if norm > a.max_force_N:
                push = [p * a.max_force_N / norm for p in push]
            else:  # he stops pushing harder once he pushes as hard as he will
                for k in range(3):
                    integral[k] += errors[k] * self.dt_s
            # a constant part (force_*_N) may come on top, e.g. carrying the weight
            fx += push[0] + a.force_x_N
            fy += push[1] + a.force_y_N
            fz += push[2] + a.force_z_N
        return fx, fy, fz
