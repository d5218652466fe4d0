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
"""
from __future__ import annotations

from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION, FirmwareMode
from firmware.config import Config

#: rounding of the commands on the wire (0.1 mm/s) and of float arithmetic
_EPS = 1.5e-4


class InvariantChecker:
    def __init__(self, config: Config):
        lim, f = config.limits, config.float
        self.v_max = (lim.velocity_max_mps, lim.velocity_max_mps, lim.winch_velocity_max_mps)
        self.dv_max = (lim.acceleration_max_mps2 * PERIOD_S, lim.acceleration_max_mps2 * PERIOD_S,
                       lim.winch_acceleration_max_mps2 * PERIOD_S)
        g = config.geometry
        self.walls = ((lim.wall_margin_m, g.workspace_x_m - lim.wall_margin_m),
                      (lim.wall_margin_m, g.workspace_y_m - lim.wall_margin_m),
                      (f.min_length_m, f.max_length_m))
        self._previous: tuple[float, float, float] | None = None
        self._was_enabled = False
        self._was_stopping = False
        self.violations: list[tuple[int, str]] = []
        self.periods = 0

    def _bad(self, cycle: int, what: str) -> None:
        if len(self.violations) < 100:
            self.violations.append((cycle, what))

    def observe(self, cycle: int, state, outputs, positions: tuple[float, float, float]) -> None:
        """One period: the state after ``step``, its outputs, and the axes' positions
        as the firmware saw them (carts, cable length)."""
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
        self._previous = cmds
        self._was_enabled = enabled
        self._was_stopping = state.mode == FirmwareMode.CONTROLLED_STOP
