"""CiA 402-like velocity-mode drives: device state machine, velocity loop,
command watchdog. The drive only ever sees commands that passed the receive
checks (CRC, counter, length); a rejected one does not feed its watchdog."""
from __future__ import annotations

import enum
import math
from collections import deque

from drivers.frames import ControlWord, StatusWord

SW = StatusWord


class DriveState(enum.Enum):
    SWITCH_ON_DISABLED = "switch_on_disabled"
    READY_TO_SWITCH_ON = "ready_to_switch_on"
    SWITCHED_ON = "switched_on"
    OPERATION_ENABLED = "operation_enabled"
    QUICK_STOP_ACTIVE = "quick_stop_active"
    FAULT = "fault"


_STATUS = {
    DriveState.SWITCH_ON_DISABLED: SW.SWITCH_ON_DISABLED | SW.VOLTAGE_ENABLED,
    DriveState.READY_TO_SWITCH_ON: SW.READY_TO_SWITCH_ON | SW.QUICK_STOP_N | SW.VOLTAGE_ENABLED,
    DriveState.SWITCHED_ON: SW.READY_TO_SWITCH_ON | SW.SWITCHED_ON | SW.QUICK_STOP_N | SW.VOLTAGE_ENABLED,
    DriveState.OPERATION_ENABLED: (SW.READY_TO_SWITCH_ON | SW.SWITCHED_ON | SW.OPERATION_ENABLED
                                   | SW.QUICK_STOP_N | SW.VOLTAGE_ENABLED),
    DriveState.QUICK_STOP_ACTIVE: (SW.READY_TO_SWITCH_ON | SW.SWITCHED_ON | SW.OPERATION_ENABLED
                                   | SW.VOLTAGE_ENABLED),
    DriveState.FAULT: SW.FAULT | SW.VOLTAGE_ENABLED,
}

_SO, _EV, _QS, _EO, _FR = (int(ControlWord.SWITCH_ON), int(ControlWord.ENABLE_VOLTAGE),
                           int(ControlWord.QUICK_STOP_N), int(ControlWord.ENABLE_OPERATION),
                           int(ControlWord.FAULT_RESET))


class Drive:
    """One axis drive. ``velocity_reference`` is what its velocity loop tracks."""

    def __init__(self, name: str, accel_max_mps2: float, quick_stop_mps2: float,
                 watchdog_cycles: int):
        self.name = name
        self.accel_max = accel_max_mps2
        self.quick_stop = quick_stop_mps2
        self.watchdog_cycles = watchdog_cycles
        self.state = DriveState.SWITCH_ON_DISABLED
        self.target_mps = 0.0
        self.velocity_reference = 0.0
        self.cycles_since_command = 0
        self.watchdog_trips = 0
        self.injected_fault = False
        #: a jam: the axis stops following its commands, the drive still reports operation enabled
        self.stalled = False
        self._last_reset = False

    @property
    def status_word(self) -> int:
        return int(_STATUS[self.state])

    def command(self, control_word: int, target_velocity_mps: float) -> None:
        """A checked command frame arrived: drive the state machine."""
        self.cycles_since_command = 0
        self.target_mps = target_velocity_mps
        cw = control_word
        reset = bool(cw & _FR)
        st = self.state
        if st == DriveState.FAULT:
            if reset and not self._last_reset and not self.injected_fault:
                self.state = DriveState.SWITCH_ON_DISABLED
        elif not cw & _EV:
            self.state = DriveState.SWITCH_ON_DISABLED  # disable voltage
        elif not cw & _QS:
            if st == DriveState.OPERATION_ENABLED:
                self.state = DriveState.QUICK_STOP_ACTIVE
            elif st != DriveState.QUICK_STOP_ACTIVE:
                self.state = DriveState.SWITCH_ON_DISABLED
        elif st == DriveState.QUICK_STOP_ACTIVE:
            pass  # leaves only through disable voltage or standstill
        elif not cw & _SO:
            self.state = DriveState.READY_TO_SWITCH_ON  # shutdown
        elif not cw & _EO:
            if st in (DriveState.READY_TO_SWITCH_ON, DriveState.OPERATION_ENABLED):
                self.state = DriveState.SWITCHED_ON
        elif st in (DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED):
            self.state = DriveState.OPERATION_ENABLED
        elif st == DriveState.READY_TO_SWITCH_ON:
            self.state = DriveState.SWITCHED_ON  # enable operation passes through switched on
        self._last_reset = reset

    def fault(self) -> None:
        self.state = DriveState.FAULT

    def period(self, dt: float, actual_velocity: float) -> None:
        """Once per cycle: the watchdog, then the reference the velocity loop tracks."""
        self.cycles_since_command += 1
        if self.injected_fault and self.state != DriveState.FAULT:
            self.state = DriveState.FAULT
        if self.state == DriveState.OPERATION_ENABLED and self.cycles_since_command > self.watchdog_cycles:
            self.state = DriveState.QUICK_STOP_ACTIVE
            self.watchdog_trips += 1
        if self.state == DriveState.OPERATION_ENABLED:
            target, rate = (0.0, self.quick_stop) if self.stalled else (self.target_mps, self.accel_max)
        else:
            # quick stop, disabled or faulted: the brake ramp brings the axis to rest
            target, rate = 0.0, self.quick_stop
        dv = rate * dt
        self.velocity_reference = min(max(target, self.velocity_reference - dv), self.velocity_reference + dv)
        if self.state == DriveState.QUICK_STOP_ACTIVE and self.velocity_reference == 0.0 \
                and abs(actual_velocity) < 1e-3:
            self.state = DriveState.SWITCH_ON_DISABLED
        if self.state != DriveState.OPERATION_ENABLED and self.state != DriveState.QUICK_STOP_ACTIVE:
            self.velocity_reference = _toward_zero(self.velocity_reference, dv)

    @property
    def enabled(self) -> bool:
        return self.state == DriveState.OPERATION_ENABLED


def _toward_zero(v: float, dv: float) -> float:
    return 0.0 if abs(v) <= dv else v - math.copysign(dv, v)


class VelocityLoop:
    """PI velocity loop of a drive with a force limit (finite bandwidth), on the axis's
    mass: a cart (with its friction, in the plant) or the winch's drum inertia and the
    payload. ``hold_N`` starts the integral at the force that holds the axis (the winch
    holding its load at power-up). The loop itself runs on the drive's motor encoder at
    a rate far above the bus's, so it sees the axis's velocity; what the drive reports on
    the bus is ``Feedback``'s."""

    def __init__(self, moving_mass_kg: float, bandwidth_hz: float, force_max_N: float,
                 hold_N: float = 0.0):
        w = 2 * math.pi * bandwidth_hz
        self.kp = moving_mass_kg * w
        self.ki = self.kp * w / 4
        self.force_max = force_max_N
        self.integral = hold_N

    def force(self, reference: float, velocity: float, dt: float) -> float:
        err = reference - velocity
        f = self.kp * err + self.integral
        if abs(f) < self.force_max:
            self.integral += self.ki * err * dt  # integrate only when not saturated
        return min(max(f, -self.force_max), self.force_max)


class Feedback:
    """A drive's position and velocity as it reports them on the bus: the position in
    whole encoder counts, latched at one SYNC and sent ``delay_cycles`` SYNCs later; the
    velocity the difference of two consecutive latched positions over the period (so it
    carries the counts' quantisation: one count per period, 5 mm/s at 10 um and 2 ms)."""

    def __init__(self, count_m: float, period_s: float, position_m: float, delay_cycles: int = 1):
        self.count_m = count_m
        self.period_s = period_s
        c = round(position_m / count_m)
        self._counts = deque([c] * (delay_cycles + 2), maxlen=delay_cycles + 2)

    def latch(self, position_m: float) -> None:
        """Each period of the drive's own clock: latch the true position."""
        self._counts.append(round(position_m / self.count_m))

    def report(self) -> tuple[float, float]:
        """(position, velocity) as the drive sends them now: the count latched delay_cycles
        periods ago and its difference to the one before (a drive computes its velocity on
        its own clock, whenever the SYNC that asks for it comes)."""
        c = self._counts
        now, before = c[1], c[0]
        return now * self.count_m, (now - before) * self.count_m / self.period_s

    def counts(self) -> int:
        """The position actual value 0x6064 the drive sends now (its TPDO1): the count
        latched delay_cycles periods ago."""
        return self._counts[1]

    def sample(self, position_m: float) -> tuple[float, float]:
        """Latch, then report (one period of the drive's clock per SYNC, as in lockstep)."""
        self.latch(position_m)
        return self.report()
