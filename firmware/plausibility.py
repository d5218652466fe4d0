"""Plausibility: is what the sources say physically possible? (SPEC 7, 14.3)

A frame can pass its CRC, counter and range checks and still be wrong: a node
that repeats its last reading with a live counter, a drive whose position
stopped while it reports a speed, a drive that does not follow its command, a
Hall sensor that slipped, a load cell that drifted. Each check here compares a
value with what physics or a redundant signal says it must be, with a
threshold and a time from the ``[plausibility]`` configuration, and names what
tripped (for the event log). ``Plausibility.check`` runs in the supervision
phase every period; its state is fixed-size (no history grows with run time).

    frozen        a noisy signal (Hall angles and length, tension, the three
                  accelerations) repeating the same code: its ADC noise floor
                  makes that impossible for a live sensor
    innovation    the angle Kalman filter's innovation ratio (NIS), averaged,
                  against a limit above what pushes give; the encoder against
                  the Hall, normalised by their noise (a chi-square of one dof:
                  both see the same angle, so no push moves it)
    position      a drive's position against its own integrated velocity, and
                  its position code unchanged while it moves or should
    following     a drive's velocity against the command it was sent (through
                  its lag), while it is in operation
    winch         the winch drive's travel against the cable the winch sensor
                  measured (redundant length); the Hall length against the
                  drum encoder (rms: a noisy Hall)
    tension       the load cell's change from one period to the next (rms): a
                  noise burst (a level off m (g - a) is a payload change as far
                  as physics can tell: the mass watch weighs the load again)
    accelerometer the accelerometer against the model's payload acceleration

The residuals are leaky mean squares over ``residual_time_s``: a step, a
drift past the limit and a noise burst all raise them; the limits are rms.
"""
from __future__ import annotations

import math

from drivers.dbc import PERIOD_S
from drivers.frames import StatusWord

from .config import Config
from .estimation import Estimates
from .inputs import CycleInputs
from .safety import F, Persist

_OPERATION_ENABLED_BIT = int(StatusWord.OPERATION_ENABLED)


def _cycles(seconds: float) -> int:
    return max(1, round(seconds / PERIOD_S))


class Frozen:
    """Identical codes from a noisy signal (fresh frames only): a leaky count, up one
    for a repeated code and down ``LEAK`` for a new one, so a sensor frozen most of
    the time (it comes back for a frame now and then) trips too, and a live one,
    whose noise repeats a code now and then, never does."""

    __slots__ = ("cycles", "count", "last")
    LEAK = 5

    def __init__(self, cycles: int):
        self.cycles = cycles
        self.count = 0
        self.last = math.nan

    def step(self, value: float) -> bool:
        self.count = self.count + 1 if value == self.last else max(0, self.count - self.LEAK)
        self.last = value
        return self.count >= self.cycles


#: periods without the accelerometer's or the winch drive's frame that count as a gap
#: (a stall), after which the accelerometer check waits for the winch acceleration to settle
ACCEL_GAP_PERIODS = 3


class LeakyMean:
    """A first-order running mean over about ``window`` periods; None resets it."""

    __slots__ = ("alpha", "value")

    def __init__(self, window_cycles: float):
        self.alpha = min(1.0, 1.0 / window_cycles)
        self.value = 0.0

    def step(self, x: float | None) -> float:
        self.value = 0.0 if x is None or x != x else self.value + self.alpha * (x - self.value)
        return self.value


class DriveCheck:
    """One drive: position against integrated velocity, velocity against command."""

    #: below this a drive may keep reporting the same position for several periods: a
    #: 10 um count lasts 2 periods at 2.5 mm/s; and an axis held in its stiction by a
    #: command of a few mm/s does not move at all, which is no frozen encoder
    MOVING_MPS = 0.01

    def __init__(self, p, window_cycles: int, follow_cycles: int, frozen_cycles: int):
        self.position_error_m = p.position_error_m
        self.follow_error_mps = p.follow_error_mps
        self.leak = 1.0 / window_cycles
        self.lag_alpha = 1.0 if p.drive_lag_s <= 0 else 1.0 - math.exp(-PERIOD_S / p.drive_lag_s)
        self.follow = Persist(follow_cycles)
        self.frozen = Persist(frozen_cycles)
        self.reset()

    def reset(self) -> None:
        self.last_position = math.nan
        self.last_velocity = 0.0
        self.periods = 0
        self.position_sum = 0.0
        self.expected_mps = 0.0
        self.follow.count = self.frozen.count = 0

    def elapse(self, periods: int) -> None:
        """Each step: the periods since the last (more than one after a late wake-up)."""
        self.periods += periods

    MAX_GAP_PERIODS = 25

    def step_position(self, position_m: float, velocity_mps: float) -> bool:
        """A fresh status: does the position moved match the velocity reported over the
        periods since the last fresh one (a status lost or late, a late wake-up of the loop:
        the drive moved on meanwhile), and does it change at all while the drive moves (or
        should)?"""
        moving = max(abs(velocity_mps), abs(self.expected_mps)) > self.MOVING_MPS
        frozen = self.frozen.step(moving and position_m == self.last_position)
        # (not NaN: there is one before; and not after a silence longer than the gap the
        # trapezoid stands for: the drive timed out then, a fault of its own, and what it did
        # meanwhile, a reset's stop included, is no velocity to integrate)
        if self.last_position == self.last_position and self.periods <= self.MAX_GAP_PERIODS:
            travelled = position_m - self.last_position
            integrated = 0.5 * (velocity_mps + self.last_velocity) * PERIOD_S * self.periods
            self.position_sum = self.position_sum * (1.0 - self.leak) + (travelled - integrated)
        self.last_position, self.last_velocity, self.periods = position_m, velocity_mps, 0
        return frozen or abs(self.position_sum) > self.position_error_m

    def step_follow(self, commanded_mps: float, velocity_mps: float, in_operation: bool, periods: int = 1) -> bool:
        """Each step: the velocity against the last command through the drive's lag (over
        ``periods``: the drive followed its last command while the loop was late)."""
        if not in_operation:
            self.expected_mps = velocity_mps
            self.follow.count = 0
            return False
        alpha = self.lag_alpha if periods == 1 else 1.0 - (1.0 - self.lag_alpha) ** periods
        self.expected_mps += alpha * (commanded_mps - self.expected_mps)
        return self.follow.step(abs(velocity_mps - self.expected_mps) > self.follow_error_mps)


class Plausibility:
    """Every plausibility check of the firmware, with its state."""

    def __init__(self, config: Config):
        p = config.plausibility
        frozen = _cycles(p.frozen_time_s)
        self.config = p
        self.frozen = {name: Frozen(frozen) for name in (
            "theta1 Hall", "theta2 Hall", "cable Hall length", "tension",
            "acceleration x", "acceleration y", "acceleration z")}
        window = p.nis_window_s / PERIOD_S
        self.nis_mean = (LeakyMean(window), LeakyMean(window))
        k = config.kalman
        self.pair_sigma_rad = math.hypot(k.encoder_noise_deg, k.hall_noise_deg) * math.pi / 180
        self.pair_mean = (LeakyMean(window), LeakyMean(window))
        # the encoder less the Hall, signed, averaged: a count jump is 1.2 of their noise on a
        # sample (the mean square above hardly moves) but 25 times the noise of this mean
        offset = p.pair_offset_time_s / PERIOD_S
        self.pair_offset = (LeakyMean(offset), LeakyMean(offset))
        a = self.pair_offset[0].alpha
        self.pair_offset_limit_rad = max(p.pair_offset_limit_deg * math.pi / 180,
                                         10.0 * self.pair_sigma_rad * math.sqrt(a / (2.0 - a)))
        #: X, Y, Z as the state's axes: each drive's status frame and its check
        self.drives = tuple((f"DRIVE_{axis}_STATUS", DriveCheck(p, _cycles(p.position_window_s),
                                                                _cycles(p.follow_time_s), frozen))
                            for axis in "XYZ")
        # residuals as leaky mean squares: a step, a drift and a noise burst all raise them
        residual = p.residual_time_s / PERIOD_S
        #: two time constants of the winch acceleration's blend (5 Hz: 64 ms)
        self.accel_settle_periods = math.ceil(2 / (2 * math.pi * config.winch.accel_blend_hz) / PERIOD_S)
        self.tension_ms, self.accelerometer_ms, self.hall_length_ms = (LeakyMean(residual) for _ in range(3))
        self._last_tension = math.nan
        #: periods in a row without the accelerometer's or the winch drive's frame new, and
        #: the periods left to let the winch acceleration settle after such a gap
        self._accel_gap = 0
        self._accel_settle = 0
        self.winch = Persist(_cycles(p.residual_time_s))
        self.winch_reference_m = math.nan
        #: what tripped last (for the event that names the fault)
        self.reasons: list[str] = []

    def reset(self) -> None:
        """After a fault reset: the redundant references are taken again."""
        for _, d in self.drives:
            d.reset()
        self.winch_reference_m = math.nan
        for mean in (*self.nis_mean, *self.pair_mean, *self.pair_offset, self.tension_ms, self.accelerometer_ms,
                     self.hall_length_ms):
            mean.step(None)

    def _frozen(self, inp: CycleInputs) -> list[str]:
        fz, fresh, out = self.frozen, inp.fresh, []
        if "CABLE_ANGLE" in fresh:
            a = inp.cable_angle
            if fz["theta1 Hall"].step(a.theta1_hall_rad):
                out.append("theta1 Hall frozen")
            if fz["theta2 Hall"].step(a.theta2_hall_rad):
                out.append("theta2 Hall frozen")
        if "WINCH_SENSOR" in fresh and fz["cable Hall length"].step(inp.winch.cable_hall_m):
            out.append("cable Hall length frozen")
        if "LOAD_CELL" in fresh and fz["tension"].step(inp.load_cell.tension_N):
            out.append("tension frozen")
        if "ACCELEROMETER" in fresh:
            a = inp.accelerometer
            # (each axis steps every frame: a frozen axis is frozen whatever the others do)
            for name, value in (("acceleration x", a.accel_x_mps2), ("acceleration y", a.accel_y_mps2),
                                ("acceleration z", a.accel_z_mps2)):
                if fz[name].step(value):
                    out.append(f"{name} frozen")
        return out

    def _innovation(self, s, inp: CycleInputs, est: Estimates) -> list[str]:
        """The Kalman innovation ratio (a push the model does not know raises it too:
        its limit is set above what pushes give), and the encoder against the Hall
        normalised by their noise (both see the same angle: only a sensor moves it), and
        their difference averaged (counts lost or gained, a small Hall step)."""
        if "CABLE_ANGLE" not in inp.fresh or not est.angle_ready:
            return []
        out, p = [], self.config
        for i, ax in enumerate(s.carts):
            m = self.nis_mean[i].step(ax.kalman.nis)
            if m > p.nis_limit:
                out.append(f"theta{i + 1} innovation ratio {m:.0f}")
            d = est.enc_hall_rad[i] / self.pair_sigma_rad
            c = self.pair_mean[i].step(d * d)
            if c > p.pair_limit:
                out.append(f"theta{i + 1} encoder against Hall: {c:.0f} times their noise")
            o = self.pair_offset[i].step(est.enc_hall_rad[i])
            if abs(o) > self.pair_offset_limit_rad + p.pair_offset_share * abs(est.theta_rad[i]):
                out.append(f"theta{i + 1} encoder {math.degrees(o):+.2f} deg off the Hall on average "
                           f"(counts lost or gained, or a Hall step)")
        return out

    def _drives(self, s, inp: CycleInputs, enabled: bool) -> tuple[list[str], list[str]]:
        physics, following = [], []
        fresh = inp.fresh
        for ax, (frame, check) in zip(s.axes, self.drives):
            d = getattr(inp, ax.drive_field)
            # one period per step (a silent drive's count too): after a pause of the loop the
            # missed ones were stepped first, quiet, so inp.periods would count them twice
            check.elapse(1)
            if d is None:
                continue
            if frame in fresh and check.step_position(d.position_m, d.velocity_mps):
                physics.append(f"drive {ax.name} position against its velocity")
            in_operation = enabled and bool(d.status_word & _OPERATION_ENABLED_BIT)
            if check.step_follow(ax.commanded, d.velocity_mps, in_operation):
                following.append(f"drive {ax.name} velocity {d.velocity_mps:+.3f} m/s against "
                                 f"{check.expected_mps:+.3f} m/s commanded")
        return physics, following

    def _winch(self, s, inp: CycleInputs, est: Estimates) -> bool:
        dz = inp.drive_z
        if dz is None or not est.length_ok:
            self.winch.count = 0
            return False
        if self.winch_reference_m != self.winch_reference_m:  # NaN: take the reference now
            self.winch_reference_m = dz.position_m - est.cable_length_m
        off = dz.position_m - est.cable_length_m - self.winch_reference_m
        return self.winch.step(abs(off) > self.config.winch_drive_disagreement_m)

    def _vertical(self, s, inp: CycleInputs, est: Estimates) -> list[str]:
        out = []
        p = self.config
        # (in float the force estimate is the operator's: the payload-change watch and the
        # tension limit judge it there)
        # the tension's change from one period to the next: its noise and the load's
        # dynamics are a few N; a noise burst is far more, and a step (a payload change,
        # which the mass watch handles) is one period's worth over the whole window
        lc = inp.load_cell
        step = lc.tension_N - self._last_tension if lc is not None and "LOAD_CELL" in inp.fresh else None
        self._last_tension = lc.tension_N if lc is not None else math.nan
        if step is not None:  # one step counts at most three times the limit: a load hooked on is no noise
            step = min(abs(step), 3.0 * p.tension_noise_N)
        f = self.tension_ms.step(None if step is None else step * step)
        if f > p.tension_noise_N ** 2:
            out.append(f"tension noisy: {math.sqrt(f):.0f} N rms from one period to the next")
        by = est.payload_accel_by_method
        # judged on data of this period from both, and not while the winch's acceleration
        # settles after a gap of ACCEL_GAP_PERIODS or more in its drive's or the
        # accelerometer's frames (a stall of the loop or of the bench: a held velocity
        # differenced, then the gap's change in one period, which its complementary filter
        # takes a few time constants to let go of); a single late frame (several a second
        # on a loaded machine) is no gap: skipped alone
        aligned = "ACCELEROMETER" in inp.fresh and "DRIVE_Z_STATUS" in inp.fresh
        if aligned:
            if self._accel_gap >= ACCEL_GAP_PERIODS:
                self._accel_settle = self.accel_settle_periods
            elif self._accel_settle:
                self._accel_settle -= 1
            self._accel_gap = 0
        else:
            self._accel_gap += 1
        acc = inp.accelerometer is not None and est.angle_ready and est.length_ok
        if not acc:
            a = self.accelerometer_ms.step(None)  # nothing to judge: the mean starts again
        elif aligned and not self._accel_settle:
            r = by["accelerometer"] - by["individual"]
            a = self.accelerometer_ms.step(r * r)
        else:  # held, neither judged nor forgotten (frequent late frames must not hide a bad one)
            a = self.accelerometer_ms.value
        if a > p.accel_residual_mps2 ** 2:
            out.append(f"accelerometer against the model's payload acceleration: {math.sqrt(a):.2f} m/s^2 rms off")
        hall = inp.winch.cable_hall_m - est.cable_length_m if inp.winch is not None and est.length_ok else None
        h = self.hall_length_ms.step(None if hall is None else hall * hall)
        if h > s.winch.monitor.limit ** 2:
            out.append(f"cable Hall length against the drum encoder: {math.sqrt(h) * 1e3:.0f} mm rms off")
        return out

    def check(self, s, inp: CycleInputs, est: Estimates, enabled: bool) -> int:
        """This period's plausibility faults (bits of safety.Fault); ``reasons`` names them."""
        physics = self._frozen(inp) + self._innovation(s, inp, est) + self._vertical(s, inp, est)
        drive_physics, following = self._drives(s, inp, enabled)
        physics += drive_physics
        active = 0
        if physics:
            active |= F.IMPLAUSIBLE_PHYSICS
        if following:
            active |= F.DRIVE_NOT_FOLLOWING
        winch = self._winch(s, inp, est)
        if winch:
            active |= F.WINCH_DISAGREEMENT
        self.reasons = physics + following + (["winch drive against the cable length"] if winch else [])
        return active

