"""Faults, their reactions, and latching (SPEC 7).

The bit numbers are those of FW_STATUS.fault_bits in the DBC. Every fault but
two stops the crane (controlled stop ramp, then drives disabled); overload and
a payload change only inhibit lifting. A fault stays latched until an explicit
reset, and a reset clears only the faults whose cause is gone; a payload change
is not latched: it lasts until the mass has been estimated again.
"""
from __future__ import annotations

from enum import IntFlag

from drivers.frames import FirmwareMode


class Fault(IntFlag):
    ANGLE_SENSOR_TIMEOUT = 1 << 0
    WINCH_SENSOR_TIMEOUT = 1 << 1
    LOAD_CELL_TIMEOUT = 1 << 2
    ACCELEROMETER_TIMEOUT = 1 << 3
    DRIVE_X_TIMEOUT = 1 << 4
    DRIVE_Y_TIMEOUT = 1 << 5
    DRIVE_Z_TIMEOUT = 1 << 6
    PENDANT_TIMEOUT = 1 << 7
    E2E_ERRORS = 1 << 8
    ENCODER_HALL_DISAGREEMENT = 1 << 9
    CABLE_ANGLE_LIMIT = 1 << 10
    SLACK_CABLE = 1 << 11
    OVERLOAD = 1 << 12
    DRIVE_FAULT = 1 << 13
    LOOP_OVERRUNS = 1 << 14  # loop timing: overruns in a row, or a late wake-up
    WALL_BREACH = 1 << 15
    IMPLAUSIBLE_VALUE = 1 << 16
    HOMING_FAILED = 1 << 17
    WINCH_DISAGREEMENT = 1 << 18
    CONFIGURATION = 1 << 19
    IMPLAUSIBLE_PHYSICS = 1 << 20  # frozen value, innovation, tension vs m(g - a), position vs velocity
    DRIVE_NOT_FOLLOWING = 1 << 21
    FOREIGN_SENDER = 1 << 22       # the firmware's own identifiers from another node
    PAYLOAD_CHANGE = 1 << 23       # not latched: lifting held until the mass is estimated again


class _Bits:
    """The fault bits as plain ints: IntFlag arithmetic costs microseconds the cycle has not."""

    def __init__(self):
        for f in Fault:
            setattr(self, f.name, int(f))


F = _Bits()
NO_FAULT = 0
#: Faults that only inhibit lifting; all others stop the crane.
INHIBIT_LIFT = F.OVERLOAD | F.PAYLOAD_CHANGE
ALL_FAULTS = (1 << len(Fault)) - 1
STOPPING = ALL_FAULTS & ~INHIBIT_LIFT
#: conditions shown with the faults but not latched: they last as long as their cause
NOT_LATCHED = F.PAYLOAD_CHANGE

ACTIVE_MODES = (FirmwareMode.COOPERATION, FirmwareMode.AUTONOMOUS, FirmwareMode.FLOAT_ONLY)


def drives_enabled(mode: FirmwareMode) -> bool:
    """The drives are in operation while the crane moves, a stop ramp included."""
    return mode in ACTIVE_MODES or mode == FirmwareMode.CONTROLLED_STOP


class LeakyBucket:
    """Counts errors and forgets one per ``leak_cycles`` clean cycles."""

    def __init__(self, limit: int, leak_cycles: int, cap: int | None = None):
        self.limit = limit
        self.leak_cycles = leak_cycles
        #: the level never rises above this (so a burst is forgotten in a bounded time)
        self.cap = limit * 2 if cap is None else cap
        self.level = 0
        self._clean = 0

    def step(self, errors: int) -> bool:
        if errors:
            self.level = min(self.cap, self.level + errors)
            self._clean = 0
        elif self.level:
            self._clean += 1
            if self._clean >= self.leak_cycles:
                self.level -= 1
                self._clean = 0
        return self.level >= self.limit


class Persist:
    """True once a condition has held for ``cycles`` periods in a row."""

    __slots__ = ("cycles", "count")

    def __init__(self, cycles: int):
        self.cycles = max(1, cycles)
        self.count = 0

    def step(self, condition: bool) -> bool:
        self.count = self.count + 1 if condition else 0
        return self.count >= self.cycles


def latch(latched: int, active: int, reset: bool) -> int:
    """Latched faults after this cycle; a reset keeps only those still active. The
    conditions that are not latched are those of this cycle."""
    kept = active if reset else latched | active
    return (kept & ~NOT_LATCHED) | (active & NOT_LATCHED)


def describe(faults: int) -> str:
    return ", ".join(f.name.lower() for f in Fault if faults & f) or "none"
