"""Cart and winch motion: positions from the drives and encoders, and
accelerations fused with the commanded trajectory (what the individual method
of paper section V-A needs)."""
from __future__ import annotations

import math


class AccelerationFusion:
    """Acceleration of an axis: the commanded one, corrected by the measured.

    The commanded acceleration is noise-free and has no lag but misses what the
    drive does not follow; the measured one (difference of the drive's velocity)
    is right on average but noisy. a = a_cmd + LPF(a_meas - a_cmd) keeps the
    best of both (a complementary filter; ``blend_hz`` is the LPF corner).
    """

    #: a velocity this many periods after the last one is not differenced against it (a
    #: drive silent that long, its TPDO1 timed out: what it did meanwhile is no acceleration)
    MAX_GAP_PERIODS = 25

    def __init__(self, blend_hz: float, dt_s: float):
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * blend_hz * dt_s)
        self.dt_s = dt_s
        self.correction = 0.0
        self._v_prev: float | None = None
        self._since = 0  # periods since the last velocity
        self.accel_mps2 = 0.0

    def step(self, velocity_mps: float | None, commanded_accel_mps2: float) -> float:
        """One period; ``velocity_mps`` None when there is none (the drive's TPDO1 timed
        out): the next is differenced over the periods that passed, not one, and not at all
        after a silence (a drive that reset). (A held velocity, a frame late once, is still
        given: differencing only fresh ones made the real-time float case's winch
        acceleration spike on the simulator's SYNC bursts, 2 failures in 6 against 0.)"""
        self._since += 1
        if velocity_mps is not None:
            if self._v_prev is not None and self._since <= self.MAX_GAP_PERIODS:
                measured = (velocity_mps - self._v_prev) / (self.dt_s * self._since)
                self.correction += self.alpha * ((measured - commanded_accel_mps2) - self.correction)
            self._v_prev, self._since = velocity_mps, 0
        self.accel_mps2 = commanded_accel_mps2 + self.correction
        return self.accel_mps2


class CableLength:
    """L_c from the drum encoder referenced to the Hall length, L_p = L_c + delta_cm (eq. 28).

    The encoder is precise but relative; the Hall is absolute but noisy. The
    encoder offset is the Hall average at start-up, then follows the Hall with
    a slow time constant so the fusion cannot drift; a persistent disagreement
    beyond its limit is a sensor fault.
    """

    TRACK_TIME_S = 20.0

    def __init__(self, dt_s: float, homing_cycles: int, cm_offset_m: float):
        self.dt_s = dt_s
        self.homing_cycles = homing_cycles
        self.cm_offset_m = cm_offset_m
        self._track = dt_s / self.TRACK_TIME_S
        self.reset()

    def reset(self) -> None:
        """Unhomed, as at power-up: the next frames reference the encoder again."""
        self._sum = 0.0
        self._n = 0
        self.offset_m: float | None = None
        self.length_m = math.nan  # L_c

    @property
    def homed(self) -> bool:
        return self.offset_m is not None

    @property
    def payload_length_m(self) -> float:
        """L_p, pivot to payload centre of mass."""
        return self.length_m + self.cm_offset_m

    def step(self, encoder_m: float | None, hall_m: float | None) -> None:
        if encoder_m is None:
            return
        if self.offset_m is None:
            self._sum += hall_m - encoder_m
            self._n += 1
            if self._n >= self.homing_cycles:
                self.offset_m = self._sum / self._n
            else:
                self.length_m = hall_m
                return
        self.offset_m += self._track * ((hall_m - encoder_m) - self.offset_m)
        self.length_m = encoder_m + self.offset_m
