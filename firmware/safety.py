"""Faults, their reactions, and latching (SPEC 7).

The bit numbers are those of FW_STATUS.fault_bits in the DBC. Every fault but
one stops the crane (controlled stop ramp, then drives disabled); overload only
inhibits lifting. A fault stays latched until an explicit reset, and a reset
clears only the faults whose cause is gone.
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


class _Bits:
    """The fault bits as plain ints: IntFlag arithmetic costs microseconds the cycle has not."""

    def __init__(self):
        for f in Fault:
            setattr(self, f.name, int(f))


F = _Bits()
NO_FAULT = 0
#: Faults that only inhibit lifting; all others stop the crane.
INHIBIT_LIFT = F.OVERLOAD
STOPPING = ((1 << 20) - 1) & ~INHIBIT_LIFT

ACTIVE_MODES = (FirmwareMode.COOPERATION, FirmwareMode.AUTONOMOUS, FirmwareMode.FLOAT_ONLY)


class LeakyBucket:
    """Counts errors and forgets one per ``leak_cycles`` clean cycles."""

    def __init__(self, limit: int, leak_cycles: int):
        self.limit = limit
        self.leak_cycles = leak_cycles
        self.level = 0
        self._clean = 0

    def step(self, errors: int) -> bool:
        if errors:
            self.level = min(self.limit * 2, self.level + errors)
            self._clean = 0
        elif self.level:
            self._clean += 1
            if self._clean >= self.leak_cycles:
                self.level -= 1
                self._clean = 0
        return self.level >= self.limit


def latch(latched: int, active: int, reset: bool) -> int:
    """Latched faults after this cycle; a reset keeps only those still active."""
    return active if reset else latched | active


def describe(faults: int) -> str:
    return ", ".join(f.name.lower() for f in Fault if faults & f) or "none"
