"""Commissioning: the Hall sensors calibrated from the crane's own frames (pure, no I/O).

A ``Calibrator`` is fed the decoded CABLE_ANGLE and WINCH_SENSOR frames of
every SYNC period, in two phases:

1. still: the payload hangs still. A still payload hangs plumb, so the mean
   nominal Hall reading of each axis is its offset (the Hall reading at a
   vertical cable), and the mean encoder reading is where the (relative)
   encoder stands at vertical. An encoder that moves more than
   ``still_max_motion_deg`` (its 0.1 s average: the encoder count and the cable's
   vibration are no motion) starts the phase again, saying why. The site's
   tape measure of the cable (pivot to attachment) gives the Hall length
   offset: mean Hall length less the tape.
2. swing: a person swings the payload by hand, a few degrees in each axis,
   the drives disabled. Each axis's Hall gain is the least-squares slope of
   (Hall - offset) against (encoder - encoder at vertical); an axis swung less
   than ``swing_min_peak_deg`` has no gain, a gain outside the configuration's
   allowed range or a fit residual beyond ``residual_max_deg`` is refused.

``crane-calibrate`` (``firmware.calibrate_cli``) runs it on the bus; the
simulator's ``hil_sim.commissioning`` on simulated frames.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields

from drivers.dbc import PERIOD_S
from drivers.frames import Accelerometer, CableAngle, WinchSensor

from .config import HallCalibration, VerticalConfig, WinchConfig
from .units import DEG, G

__all__ = ["AxisCalibration", "CalibrationResult", "CalibrationSettings", "Calibrator"]

AXES = ("x", "y")  # theta1 (bridge, XZ plane), theta2 (trolley, YZ plane)
_SMOOTH_S = 0.1    # the still check's average: longer than the 9 Hz cable vibration


def _range(cls, name: str) -> tuple[float, float]:
    meta = next(f for f in fields(cls) if f.name == name).metadata
    return meta["lo"], meta["hi"]


#: what the configuration allows (the calibration never writes what load() would refuse)
GAIN_RANGE = _range(HallCalibration, "hall_gain")
ACCEL_GAIN_RANGE = _range(VerticalConfig, "accel_axial_gain")
OFFSET_RANGE_RAD = _range(HallCalibration, "hall_offset_rad")
LENGTH_OFFSET_RANGE_M = _range(WinchConfig, "hall_offset_m")


@dataclass(frozen=True)
class CalibrationSettings:
    still_s: float = 5.0
    swing_s: float = 10.0
    still_max_motion_deg: float = 0.1
    swing_min_peak_deg: float = 2.0
    #: fit residual (rms) beyond which the Hall is bad: three times its 0.3 deg noise
    residual_max_deg: float = 1.0
    #: the tape: pivot to attachment, measured during the still phase; None: the length offset is left
    tape_length_m: float | None = None

    def periods(self, seconds: float) -> int:
        return max(1, round(seconds / PERIOD_S))


@dataclass(frozen=True)
class AxisCalibration:
    axis: str                       # "x" or "y"
    hall_offset_rad: float          # mean nominal Hall reading, still
    encoder_vertical_rad: float     # mean encoder reading, still
    hall_gain: float = math.nan     # slope of the swing fit (NaN: not fitted)
    residual_rad: float = math.nan  # rms of the fit's residual
    peak_rad: float = 0.0           # largest encoder excursion from vertical in the swing
    samples: int = 0                # swing samples fitted


@dataclass(frozen=True)
class CalibrationResult:
    axes: tuple[AxisCalibration, ...]
    hall_length_m: float                 # mean Hall length, still
    tape_length_m: float | None
    length_offset_m: float | None        # None: no tape given, left as it is
    problems: tuple[str, ...] = ()
    #: the accelerometer's axial reading, still, over the gravity it feels there (NaN: no
    #: ACCELEROMETER frame came): its sensitivity and zero at 1 g, taken off every reading
    accel_axial_gain: float = math.nan

    @property
    def ok(self) -> bool:
        return not self.problems

    def overrides(self) -> dict:
        """The configuration keys measured (nested, for Config.with_ or a TOML file)."""
        out: dict = {"angle_sensor": {a.axis: {"hall_offset_rad": a.hall_offset_rad, "hall_gain": a.hall_gain}
                                      for a in self.axes}}
        if self.length_offset_m is not None:
            out["winch"] = {"hall_offset_m": self.length_offset_m}
        if math.isfinite(self.accel_axial_gain):
            out["vertical"] = {"accel_axial_gain": self.accel_axial_gain}
        return out

    def table(self) -> list[str]:
        """What was measured, a short table."""
        lines = ["axis  Hall offset  Hall gain  fit residual  swing peak",
                 *(f"{a.axis:<4}  {a.hall_offset_rad / DEG:8.3f} deg  {a.hall_gain:9.4f}  "
                   f"{a.residual_rad / DEG:8.3f} deg  {a.peak_rad / DEG:6.2f} deg" for a in self.axes)]
        if self.length_offset_m is None:
            lines.append(f"cable  Hall length {self.hall_length_m:.4f} m; no tape length given: "
                         "[winch] hall_offset_m left as it is")
        else:
            lines.append(f"cable  Hall length {self.hall_length_m:.4f} m, tape {self.tape_length_m:.4f} m: "
                         f"Hall length offset {self.length_offset_m * 1e3:+.1f} mm")
        if math.isfinite(self.accel_axial_gain):
            lines.append(f"accelerometer  reads {self.accel_axial_gain:.4f} g still: [vertical] accel_axial_gain")
        else:
            lines.append("accelerometer  no frame while still: [vertical] accel_axial_gain left as it is")
        return lines


class _Smoothed:
    """A moving average of the last n values, and its range since the last reset."""

    def __init__(self, n: int):
        self.window: deque = deque(maxlen=n)
        self.total = 0.0
        self.lo = math.inf
        self.hi = -math.inf

    def add(self, x: float) -> float:
        if len(self.window) == self.window.maxlen:
            self.total -= self.window[0]
        self.window.append(x)
        self.total += x
        mean = self.total / len(self.window)
        if len(self.window) == self.window.maxlen:
            self.lo, self.hi = min(self.lo, mean), max(self.hi, mean)
        return self.hi - self.lo if self.hi >= self.lo else 0.0

    def restart(self) -> None:
        self.lo, self.hi = math.inf, -math.inf


@dataclass
class _Sums:
    n: int = 0
    s: list = field(default_factory=lambda: [0.0] * 5)  # sums: enc1, enc2, hall1, hall2, length


class Calibrator:
    """The two phases, fed one period's fresh frames at a time: ``phase`` is
    "still", "swing" or "done"; ``events`` the lines worth telling the site."""

    def __init__(self, settings: CalibrationSettings | None = None):
        self.settings = settings or CalibrationSettings()
        self.phase = "still"
        self.events: list[str] = []
        self.restarts = 0
        self._quiet_periods = 1 << 30  # periods since the last restart told
        n = max(1, round(_SMOOTH_S / PERIOD_S))
        self._smooth = (_Smoothed(n), _Smoothed(n))
        self._still = _Sums()
        self._lengths: list[float] = []
        self._axial: list[float] = []
        self._accel_gain = math.nan
        self._vertical: tuple[AxisCalibration, ...] = ()
        self._length_m = math.nan
        # swing: per axis sums of x^2, x y, y^2 and the peak
        self._swing = [[0.0, 0.0, 0.0, 0.0] for _ in AXES]
        self._swing_n = 0
        self.result: CalibrationResult | None = None

    # -- the frames --------------------------------------------------------------------
    def add(self, angle: CableAngle | None, winch: WinchSensor | None = None,
            accel: Accelerometer | None = None) -> str:
        """One period's fresh frames (None: none came); returns the phase after it."""
        if self.phase == "still":
            if winch is not None:
                self._lengths.append(winch.cable_hall_m)
            if accel is not None:
                self._axial.append(accel.accel_z_mps2)
            if angle is not None:
                self._add_still(angle)
        elif self.phase == "swing" and angle is not None:
            self._add_swing(angle)
        return self.phase

    def _add_still(self, a: CableAngle) -> None:
        s = self.settings
        self._quiet_periods += 1
        for k, (axis, enc) in enumerate(zip(AXES, (a.theta1_enc_rad, a.theta2_enc_rad))):
            moved = self._smooth[k].add(enc)
            if moved > s.still_max_motion_deg * DEG:
                self._restart(f"still: the payload moved {moved / DEG:.2f} deg in {axis} (at most "
                              f"{s.still_max_motion_deg:g} deg): the still phase starts again")
                return
        st = self._still
        st.n += 1
        for k, v in enumerate((a.theta1_enc_rad, a.theta2_enc_rad, a.theta1_hall_rad, a.theta2_hall_rad)):
            st.s[k] += v
        if st.n >= s.periods(s.still_s):
            self._end_still()

    def _restart(self, why: str) -> None:
        # said once a second at most: a payload that keeps moving restarts the phase at every frame
        if self._quiet_periods >= self.settings.periods(1.0):
            self.events.append(why)
            self._quiet_periods = 0
        self.restarts += 1
        self._still = _Sums()
        self._lengths.clear()
        self._axial.clear()
        for sm in self._smooth:
            sm.restart()

    def _end_still(self) -> None:
        st = self._still
        self._vertical = tuple(AxisCalibration(axis, st.s[2 + k] / st.n, st.s[k] / st.n)
                               for k, axis in enumerate(AXES))
        self._length_m = sum(self._lengths) / len(self._lengths) if self._lengths else math.nan
        # still (and vertical: the Hall offsets are taken so), the sensor on the cable feels
        # gravity along it alone, -g
        self._accel_gain = (sum(self._axial) / len(self._axial)) / -G if self._axial else math.nan
        self.phase = "swing"
        self.events.append(f"still: done ({self.settings.still_s:g} s). Now swing the payload by hand, a few "
                           f"degrees in x and in y (at least {self.settings.swing_min_peak_deg:g} deg), "
                           f"for {self.settings.swing_s:g} s")

    def _add_swing(self, a: CableAngle) -> None:
        for k, (enc, hall) in enumerate(((a.theta1_enc_rad, a.theta1_hall_rad),
                                         (a.theta2_enc_rad, a.theta2_hall_rad))):
            v = self._vertical[k]
            x, y = enc - v.encoder_vertical_rad, hall - v.hall_offset_rad
            acc = self._swing[k]
            acc[0] += x * x
            acc[1] += x * y
            acc[2] += y * y
            acc[3] = max(acc[3], abs(x))
        self._swing_n += 1
        if self._swing_n >= self.settings.periods(self.settings.swing_s):
            self.result = self._finish()
            self.phase = "done"

    # -- the result ----------------------------------------------------------------------
    def _finish(self) -> CalibrationResult:
        s, problems, axes = self.settings, [], []
        for v, (sxx, sxy, syy, peak) in zip(self._vertical, self._swing):
            axis = v.axis
            if not OFFSET_RANGE_RAD[0] <= v.hall_offset_rad <= OFFSET_RANGE_RAD[1]:
                problems.append(f"{axis}: Hall offset {v.hall_offset_rad / DEG:.2f} deg outside the allowed "
                                f"[{OFFSET_RANGE_RAD[0] / DEG:g}, {OFFSET_RANGE_RAD[1] / DEG:g}] deg: check the sensor")
            if peak < s.swing_min_peak_deg * DEG:
                problems.append(f"{axis}: swung {peak / DEG:.2f} deg at most, at least {s.swing_min_peak_deg:g} deg "
                                f"needed: swing the payload more in {axis}")
                axes.append(AxisCalibration(axis, v.hall_offset_rad, v.encoder_vertical_rad, peak_rad=peak,
                                            samples=self._swing_n))
                continue
            gain = sxy / sxx
            residual = math.sqrt(max(0.0, syy - 2 * gain * sxy + gain * gain * sxx) / self._swing_n)
            if not GAIN_RANGE[0] <= gain <= GAIN_RANGE[1]:
                problems.append(f"{axis}: Hall gain {gain:.3f} outside the allowed [{GAIN_RANGE[0]:g}, "
                                f"{GAIN_RANGE[1]:g}]: check the sensor and its wiring")
            if residual > s.residual_max_deg * DEG:
                problems.append(f"{axis}: Hall against encoder residual {residual / DEG:.2f} deg rms (at most "
                                f"{s.residual_max_deg:g}): the Hall sensor is bad or the encoder slips")
            axes.append(AxisCalibration(axis, v.hall_offset_rad, v.encoder_vertical_rad, gain, residual, peak,
                                        self._swing_n))
        offset = None
        if s.tape_length_m is not None:
            if not math.isfinite(self._length_m):
                problems.append("cable: no WINCH_SENSOR frame came while the payload hung still")
            else:
                offset = self._length_m - s.tape_length_m
                lo, hi = LENGTH_OFFSET_RANGE_M
                if not lo <= offset <= hi:
                    problems.append(f"cable: Hall length {self._length_m:.3f} m against the tape {s.tape_length_m:.3f} m "
                                    f"is {offset * 1e3:+.0f} mm off, beyond the allowed [{lo * 1e3:g}, {hi * 1e3:g}] mm: "
                                    f"check the tape (pivot to attachment) and the sensor")
        gain = self._accel_gain
        if math.isfinite(gain) and not ACCEL_GAIN_RANGE[0] <= gain <= ACCEL_GAIN_RANGE[1]:
            problems.append(f"accelerometer: it reads {gain:.3f} g still, outside the allowed "
                            f"[{ACCEL_GAIN_RANGE[0]:g}, {ACCEL_GAIN_RANGE[1]:g}]: check its mounting (in line with "
                            f"the cable) and the sensor")
        return CalibrationResult(tuple(axes), self._length_m, s.tape_length_m, offset, tuple(problems), gain)
