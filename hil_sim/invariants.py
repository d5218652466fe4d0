"""The safety invariants (SPEC 14) checked on every period of a simulated run.

What a crane next to a person must never do, whatever the scenario: the
checker watches the commands the firmware sends, the state it decided them
in and the plant they act on, and records every violation with its period.
Lockstep runs it on every run (``Lockstep.violations``), so every simulated
test of the suite checks the invariants, not only the tests written for them.

    speed       no command beyond its axis's speed limit
    accel       while the drives are enabled, no command changes by more than
                the axis's acceleration limit in one period, in any mode, stop
                ramps and walls included
    disabled    a disabled drive is sent zero
    homing      the drives are enabled only with the angle and the cable
                length homed
    wall        at or beyond a virtual wall, no command further out
    stop        a controlled stop never commands more speed than it had
    intent      no motion without intent, judged on the simulator's truth (per axis,
                the payload's position and the operator's force on it): while the drives
                are enabled outside the autonomous mode and nobody touches the payload
                along an axis (below TOUCH_N), whenever it hangs settled under the cart
                (its swing about the cart below SWING_M) it is no further than INTENT_M
                back from the furthest point it reached (inside the walls) along the way
                it was carried when he let go (payload and cart moving the same way), and
                no further than INTENT_M from where it came to rest: where he let go of it
                if it was settled then, else where it first settled (let go swinging about a
                cart at rest, or leaning on a wall), or, let go while carried, where it was
                first settled and below STILL_MPS for STILL_S. Vertically the cable's length
                is judged (the winch has no swing; a lean lifts the payload by L theta^2 / 2,
                a payload added stretches the rope), untouched meaning no force on the
                payload at all (a push along a leaning cable is one in float). A touch, a
                disabled drive or an autonomous move starts the judgement again. Not judged:
                motion that a fault's stop and disabled drives end before it settles.
"""
from __future__ import annotations

import math

from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION, FirmwareMode
from firmware.config import Config
from firmware.units import G

#: rounding of the commands on the wire (0.1 mm/s) and of float arithmetic
_EPS = 1.5e-4

#: intent: "beyond a few mm" (SPEC 14.1; issue 14's walk-back target is 5 mm)
INTENT_M = 0.005
#: intent: the payload hangs settled under the cart when its swing about it (the amplitude
#: from its offset and its speed against the cart's, sqrt(d^2 + (v / omega)^2)) is below this
#: (helper-28: a swing of 3-6 mm passed below 5 mm/s for 0.5 s at each turning point, which
#: an earlier speed-only rest took for rest, and the next turning point for 5 mm of motion)
SWING_M = 0.002
#: intent: the cart's speed in that swing is its mean over this (a light payload's cart
#: jitters at the cable vibration's 9 Hz, +-20 mm/s, which the payload does not follow)
CART_SPEED_TAU_S = 0.2
#: intent: settled and below STILL_MPS for STILL_S, a payload let go while carried is at rest
STILL_S = 0.5
STILL_MPS = 0.005
#: intent: below this the operator's force is no intent (N; half the cooperation's deadband:
#: helper-28's 0.02 N touch let a 65 mm walk-back pass)
TOUCH_N = 0.5
#: intent: the payload's speed along an axis when he lets go, below which it had no way
MOVING_MPS = 0.002
_JUDGED_MODES = frozenset((FirmwareMode.IDLE, FirmwareMode.COOPERATION, FirmwareMode.CONTROLLED_STOP,
                           FirmwareMode.FLOAT_ONLY))


class _Untouched:
    """The judgement of one axis since the operator last let go (SPEC 14.1)."""

    __slots__ = ("way", "furthest", "rest", "still", "told", "lo", "hi")

    def __init__(self, position: float, speed: float, cart_speed: float, lo: float, hi: float,
                 settled: bool):
        # carried (the cart moving too, the same way), not a swing about a cart at rest
        carried = abs(speed) > MOVING_MPS and abs(cart_speed) > MOVING_MPS and speed * cart_speed > 0
        self.way = (1.0 if speed > 0 else -1.0) if carried else 0.0
        self.lo, self.hi = lo, hi
        self.furthest = self.way * self._inside(position)
        # no way and settled: at rest where he let go (a winch has no swing: always)
        self.rest: float | None = position if self.way == 0.0 and settled else None
        self.still = 0
        self.told = False

    def _inside(self, position: float) -> float:
        """Clipped to the walls: a payload let go leaning past a wall swings back under the
        cart held at it (physics, not a walk-back)."""
        return min(max(position, self.lo), self.hi)

    def step(self, position: float, speed: float, settled: bool, still_periods: int) -> str | None:
        """One period; a violation's text, once per judgement."""
        inside = self._inside(position)
        self.furthest = max(self.furthest, self.way * inside)
        if not settled or self.told:
            self.still = 0
            return None
        self.still = self.still + 1 if abs(speed) < STILL_MPS else 0
        if self.rest is None and (self.way == 0.0 or self.still >= still_periods):
            self.rest = position  # (let go swinging about a cart at rest: from where it settles)
        back = self.furthest - self.way * inside
        if self.way != 0.0 and back > INTENT_M:
            self.told = True
            return f"walked back {back * 1000:.1f} mm after the let-go"
        if self.rest is not None and abs(position - self.rest) > INTENT_M:
            self.told = True
            return f"moved {(position - self.rest) * 1000:+.1f} mm by itself from rest"
        return None


def _cart_walls(config: Config) -> tuple[tuple[float, float], tuple[float, float]]:
    """The carts' virtual walls (x, y): the workspace less the wall margin."""
    lim, g = config.limits, config.geometry
    return ((lim.wall_margin_m, g.workspace_x_m - lim.wall_margin_m),
            (lim.wall_margin_m, g.workspace_y_m - lim.wall_margin_m))


def intent_inputs(s, force_N: tuple[float, float, float]):
    """What the intent check takes of the simulator's truth (``s`` with hil_sim.plant's
    PlantState names: px, vpx, cx, vcx, ..., length_m, length_rate_mps; ``force_N`` the
    operator's): per axis (position, speed, the operator's force, the cart's speed), with
    the winch as minus the cable's length (up positive) touched by any force; the carts'
    positions; the cable's length. As InvariantChecker.observe and IntentCheck.step take them."""
    fx, fy, fz = force_N
    payload = ((s.px, s.vpx, fx, s.vcx), (s.py, s.vpy, fy, s.vcy),
               (-s.length_m, -s.length_rate_mps, abs(fx) + abs(fy) + abs(fz), -s.length_rate_mps))
    return payload, (s.cx, s.cy), s.length_m


class InvariantChecker:
    def __init__(self, config: Config):
        lim, f = config.limits, config.float
        self.v_max = (lim.velocity_max_mps, lim.velocity_max_mps, lim.winch_velocity_max_mps)
        self.dv_max = (lim.acceleration_max_mps2 * PERIOD_S, lim.acceleration_max_mps2 * PERIOD_S,
                       lim.winch_acceleration_max_mps2 * PERIOD_S)
        self.walls = (*_cart_walls(config), (f.min_length_m, f.max_length_m))
        self._previous: tuple[float, float, float] | None = None
        self._was_enabled = False
        self._was_stopping = False
        self.violations: list[tuple[int, str]] = []
        self.periods = 0
        self._intent = IntentCheck(config)

    def _bad(self, cycle: int, what: str) -> None:
        if len(self.violations) < 100:
            self.violations.append((cycle, what))

    def observe(self, cycle: int, state, outputs, positions: tuple[float, float, float],
                payload=None, carts=None, length_m: float = math.nan) -> None:
        """One period: the state after ``step``, its outputs, and the axes' positions
        as the firmware saw them (carts, cable length); ``payload``: the simulator's truth,
        per axis (x, y: the payload's position, its speed, the operator's force on it, the
        cart's speed; z: minus the cable's length, minus its rate twice, the operator's whole
        force), for the intent check (None: not judged), with the carts' true positions
        ``carts`` and the cable's true length (the payload's swing about the carts)."""
        self.periods += 1
        cmds = tuple(c.target_velocity_mps for c in outputs.commands)
        enabled = outputs.commands[0].control_word == int(CW_ENABLE_OPERATION)
        for i, v in enumerate(cmds):
            axis = "XYZ"[i]
            if abs(v) > self.v_max[i] + _EPS:
                self._bad(cycle, f"speed: {axis} commanded {v:+.4f} m/s beyond {self.v_max[i]} m/s")
            if not enabled and v != 0.0:
                self._bad(cycle, f"disabled: {axis} sent {v:+.4f} m/s with its drive disabled")
            if enabled and self._was_enabled and self._previous is not None \
                    and abs(v - self._previous[i]) > self.dv_max[i] + _EPS:
                self._bad(cycle, f"accel: {axis} changed by {v - self._previous[i]:+.4f} m/s in one period "
                                 f"(mode {FirmwareMode(state.mode).name})")
            lo, hi = self.walls[i]
            x = positions[i]
            if x == x and ((x >= hi and v > _EPS and (self._previous is None or v > self._previous[i] + _EPS))
                           or (x <= lo and v < -_EPS and (self._previous is None or v < self._previous[i] - _EPS))):
                self._bad(cycle, f"wall: {axis} at {x:.4f} m commanded further out ({v:+.4f} m/s)")
            if state.mode == FirmwareMode.CONTROLLED_STOP and self._was_stopping and self._previous is not None \
                    and abs(v) > abs(self._previous[i]) + _EPS:
                self._bad(cycle, f"stop: {axis} sped up during a controlled stop ({v:+.4f} m/s)")
        if enabled and not all(ax.homed for ax in state.axes):
            self._bad(cycle, "homing: drives enabled with the angle or the cable length unhomed")
        if payload is not None:
            for what in self._intent.step(state.mode, enabled, payload, carts, length_m):
                self._bad(cycle, what)
        self._previous = cmds
        self._was_enabled = enabled
        self._was_stopping = state.mode == FirmwareMode.CONTROLLED_STOP


class IntentCheck:
    """SPEC 14.1 over a run, one period (or one recorded row ``dt_s`` apart) at a time: the
    checker's ``intent`` (the module's docstring); also run on the two-process HIL runs'
    records (``intent_of_record``)."""

    def __init__(self, config: Config, dt_s: float = PERIOD_S):
        self._walls = (*_cart_walls(config), (-math.inf, math.inf))
        self._untouched: list[_Untouched | None] = [None, None, None]
        self._still_periods = max(1, round(STILL_S / dt_s))
        self._alpha = min(1.0, dt_s / CART_SPEED_TAU_S)
        self._cart_speed = [0.0, 0.0]
        self._bad_truth = False

    def step(self, mode, enabled: bool, payload, carts=None, length_m: float = math.nan) -> list[str]:
        """``payload`` as InvariantChecker.observe takes it, ``carts`` the carts' positions
        (x, y) and ``length_m`` the cable's (their swing: None, no swing judged); the
        violations' texts."""
        judged = enabled and mode in _JUDGED_MODES
        found = []
        omega = math.sqrt(G / length_m) if length_m > 0.0 else math.nan
        for i, (position, speed, force, cart_speed) in enumerate(payload):
            if not all(map(math.isfinite, (position, speed, force, cart_speed))):
                if not self._bad_truth:
                    self._bad_truth = True
                    found.append(f"intent: {'XYZ'[i]} not judged: the truth is not finite")
                self._untouched[i] = None
                continue
            settled = True
            if i < 2:
                self._cart_speed[i] += self._alpha * (cart_speed - self._cart_speed[i])
                if carts is not None:
                    lean, swing = position - carts[i], (speed - self._cart_speed[i]) / omega
                    settled = lean * lean + swing * swing < SWING_M * SWING_M
            u = self._untouched[i]
            if not judged or abs(force) > TOUCH_N:
                self._untouched[i] = None
                continue
            if u is None:
                lo, hi = self._walls[i]
                self._untouched[i] = u = _Untouched(position, speed, cart_speed, lo, hi, settled)
            what = u.step(position, speed, settled, self._still_periods)
            if what is not None:
                found.append(f"intent: {'XYZ'[i]} untouched {what} (mode {FirmwareMode(mode).name})")
        return found


def intent_of_record(truth: list[dict], modes: list[tuple[float, float]],
                     config: Config | None = None) -> list[tuple[float, str]]:
    """The intent check over a recorded run (hil_sim.bench's truth.csv rows, every period,
    and the firmware's mode at times ``modes`` [(t_s, mode)], sorted, as its signals.csv
    has it): [(t_s, violation)]. A drive is enabled when the truth says operation_enabled."""
    if len(truth) < 2:
        return []
    check = IntentCheck(config or Config(), truth[1]["t_s"] - truth[0]["t_s"])
    found, k, mode = [], 0, FirmwareMode.STARTUP
    for r in truth:
        while k < len(modes) and modes[k][0] <= r["t_s"] + 1e-9:
            mode = FirmwareMode(int(modes[k][1]))
            k += 1
        enabled = r["drive_x"] == "operation_enabled"
        inputs = intent_inputs(_RecordedState(r), (r["force_x_N"], r["force_y_N"], r["force_z_N"]))
        found += [(r["t_s"], what) for what in check.step(mode, enabled, *inputs)]
    return found


class _RecordedState:
    """A truth.csv row under the PlantState names intent_inputs reads."""

    __slots__ = ("px", "vpx", "cx", "vcx", "py", "vpy", "cy", "vcy", "length_m", "length_rate_mps")

    def __init__(self, r: dict):
        self.px, self.vpx, self.cx, self.vcx = r["px_m"], r["vpx_mps"], r["x_m"], r["vx_mps"]
        self.py, self.vpy, self.cy, self.vcy = r["py_m"], r["vpy_mps"], r["y_m"], r["vy_mps"]
        self.length_m, self.length_rate_mps = r["length_m"], r["length_rate_mps"]
