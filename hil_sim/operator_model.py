"""The operator: scripted forces on the payload and two human models.

``impulse`` and ``steady`` apply a fixed force for their duration.

``hold_speed`` is a person as a force source: force proportional to the speed
error he perceived a reaction delay ago, plus (``integral_gain_Nspm_per_s``)
its integral, up to what he is willing to push; when it ends he lets go. Its
whole "arm" acts through the reaction delay, so with a high gain it oscillates
on its own against any soft load (against the float admittance, gain 150 N s/m
behind 0.15 s leaves 4-20 deg of phase margin: a 1.5 Hz swing). Kept for the
scenarios and golden traces recorded with it.

``arm`` is a person holding the payload through a compliant arm. The hand is a
point joined to the payload by a spring-damper: the force on the payload is
k (x_hand - x_payload) + c (v_hand - v_payload). The person's intent acts on the
hand, not on the force: he moves his hand at the speed he wants, reached with
his own limited bandwidth (critically damped, no jerk at the start, as the
smooth bell-shaped speed profiles of voluntary reaching, Flash & Hogan 1985),
plus a small correction on the payload speed error he saw a reaction delay ago
(~0.1-0.2 s for a voluntary correction, McRuer & Jex 1967). The arm's own
stiffness and damping act at once (muscle visco-elasticity and short reflexes,
no voluntary delay): hand endpoint stiffness a few hundred to ~1000 N/m and
damping of some tens of N s/m (Mussa-Ivaldi, Hogan & Bizzi 1985; Tsuji et al.
1995; Perreault, Kirsch & Crago 2004). The defaults (400 N/m, 25 N s/m) are a
relaxed arm in the middle of those ranges. The spring integrates the speed
difference, so the payload reaches the hand's speed without any integral in
the person; the correction stays small (a larger one adds a second, delayed
integrator on top of the spring's and the loop overshoots). The hand's mass
(1-3 kg, gripping the payload) moves with the payload: it would only add to
the inertia the person feels and is left out. The force is capped at
``max_force_N``: there the arm yields (the hand is held back). When the action
ends he lets go.
"""
from __future__ import annotations

import math
from collections import deque

from .scenario import OperatorAction

_PERSONS = ("hold_speed", "arm")


class _Arm:
    """State of one ``arm`` action: hand minus payload position, hand speed and
    acceleration per axis."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.deflection = [0.0, 0.0, 0.0]
        self.v_hand: list[float] | None = None  # set from the payload's speed when he takes hold
        self.a_hand = [0.0, 0.0, 0.0]


class Operator:
    def __init__(self, actions: tuple[OperatorAction, ...], dt_s: float):
        self.actions = actions
        self.dt_s = dt_s
        delay = max((a.delay_s for a in actions if a.kind in _PERSONS), default=0.0)
        self._seen: deque = deque(maxlen=max(1, round(delay / dt_s)) + 1)
        self._integral = [[0.0, 0.0, 0.0] for _ in actions]  # per action, m of speed error
        self._arms = [_Arm() for _ in actions]

    def force(self, t_s: float, payload_velocity: tuple[float, float, float]) -> tuple[float, float, float]:
        """Force on the payload (N, world frame) at time t."""
        self._seen.append(payload_velocity)
        fx = fy = fz = 0.0
        for n, a in enumerate(self.actions):
            if not a.start_s <= t_s < a.start_s + a.duration_s:
                if a.kind == "arm":
                    self._arms[n].reset()  # he lets go
                continue
            if a.kind in ("impulse", "steady"):
                fx, fy, fz = fx + a.force_x_N, fy + a.force_y_N, fz + a.force_z_N
                continue
            lag = min(len(self._seen) - 1, round(a.delay_s / self.dt_s))
            seen = self._seen[-1 - lag]
            targets = (a.speed_x_mps, a.speed_y_mps, a.speed_z_mps)
            if a.kind == "arm":
                push = self._arm(a, self._arms[n], targets, seen, payload_velocity)
            else:
                push = self._hold_speed(a, self._integral[n], targets, seen)
            # a constant part (force_*_N) may come on top, e.g. carrying the weight
            fx += push[0] + a.force_x_N
            fy += push[1] + a.force_y_N
            fz += push[2] + a.force_z_N
        return fx, fy, fz

    def _hold_speed(self, a: OperatorAction, integral: list[float], targets, seen) -> list[float]:
        # the person controls the axes he was asked to hold a speed on (non-zero
        # targets) and leaves the others alone
        errors = [target - v if target else 0.0 for target, v in zip(targets, seen)]
        push = [a.gain_Nspm * e + a.integral_gain_Nspm_per_s * i for e, i in zip(errors, integral)]
        norm = math.sqrt(sum(p * p for p in push))
        if norm > a.max_force_N:
            push = [p * a.max_force_N / norm for p in push]
        else:  # he stops pushing harder once he pushes as hard as he will
            for k in range(3):
                integral[k] += errors[k] * self.dt_s
        return push

    def _arm(self, a: OperatorAction, arm: _Arm, targets, seen, now) -> list[float]:
        dt, k, c = self.dt_s, a.arm_stiffness_Npm, a.arm_damping_Nspm
        w = 2 * math.pi * a.hand_bandwidth_hz
        if arm.v_hand is None:  # he takes hold: the hand moves with the payload, the arm relaxed
            arm.v_hand = list(now)
        push = [0.0, 0.0, 0.0]
        for i, (target, v_seen, v) in enumerate(zip(targets, seen, now)):
            if not target:  # only the axes he was asked to move
                arm.v_hand[i] = v
                continue
            wanted = target + a.correction_gain * (target - v_seen)
            arm.a_hand[i] += dt * (w * w * (wanted - arm.v_hand[i]) - 2 * w * arm.a_hand[i])
            arm.v_hand[i] += dt * arm.a_hand[i]
            arm.deflection[i] += dt * (arm.v_hand[i] - v)
            push[i] = k * arm.deflection[i] + c * (arm.v_hand[i] - v)
        norm = math.sqrt(sum(p * p for p in push))
        if norm > a.max_force_N:  # the arm yields: the hand is held back where it pushes that hard
            for i in range(3):
                if targets[i]:
                    push[i] *= a.max_force_N / norm
                    arm.deflection[i] = (push[i] - c * (arm.v_hand[i] - now[i])) / k
        return push
