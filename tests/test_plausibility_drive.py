"""A drive's reported position against its reported velocity (firmware.plausibility
DriveCheck): what the drive moved between two fresh status frames is judged over the
periods that really passed, a status lost or a late wake-up of the loop included."""
import pytest

from drivers.dbc import PERIOD_S
from firmware.config import Config
from firmware.plausibility import DriveCheck

P = Config().plausibility
SPEED = 0.4  # m/s, a brisk push


def _check() -> DriveCheck:
    return DriveCheck(P, round(P.position_window_s / PERIOD_S), round(P.follow_time_s / PERIOD_S),
                      round(P.frozen_time_s / PERIOD_S))


def _drive(check: DriveCheck, cycles: int, *, fresh_every: int = 1, late_every: int = 0, late_periods: int = 1,
           jump_at: int | None = None, jump_m: float = 0.0) -> int | None:
    """The drive moves at SPEED; the loop steps, now and then late, and sees a fresh status
    every ``fresh_every``-th step. Returns the first step the check trips, or None."""
    x = 0.0
    for k in range(cycles):
        periods = late_periods if late_every and k % late_every == late_every - 1 else 1
        x += SPEED * PERIOD_S * periods
        if jump_at is not None and k == jump_at:
            x += jump_m
        check.elapse(periods)
        if k % fresh_every == 0 and check.step_position(x, SPEED):
            return k
    return None


@pytest.mark.parametrize("fresh_every", [1, 2, 4, 10])
def test_status_frames_lost_are_not_a_position_error(fresh_every):
    assert _drive(_check(), 2000, fresh_every=fresh_every) is None


@pytest.mark.parametrize("late_periods", [2, 10, 30])
def test_late_wake_ups_while_moving_are_not_a_position_error(late_periods):
    # (a stall of the shared machine: the drive moved on at its speed meanwhile)
    assert _drive(_check(), 2000, late_every=7, late_periods=late_periods) is None


def test_a_position_jump_past_the_limit_trips_at_once_and_one_below_does_not():
    over, under = P.position_error_m * 1.1, P.position_error_m * 0.9
    assert _drive(_check(), 600, jump_at=300, jump_m=over) == 300
    assert _drive(_check(), 600, jump_at=300, jump_m=under) is None
    # a jump while frames are lost counts the same
    assert _drive(_check(), 600, fresh_every=3, jump_at=300, jump_m=over) == 300


def test_a_position_that_runs_slower_than_its_velocity_trips():
    # the position runs at 60 % of the velocity reported: a slipping encoder
    check, x, tripped = _check(), 0.0, None
    for k in range(1000):
        x += 0.6 * SPEED * PERIOD_S
        check.elapse(1)
        if check.step_position(x, SPEED):
            tripped = k
            break
    # (leaky sum over position_window_s: 0.16 mm a period against position_error_m)
    per_period = 0.4 * SPEED * PERIOD_S
    assert tripped == pytest.approx(P.position_error_m / per_period, rel=0.35)




def _accelerometer_verdicts(residual, gap_every: int = 0, gap: int = 2, periods: int = 1500):
    """Plausibility's accelerometer check alone over ``periods``: ``residual(k)`` is the
    accelerometer's payload acceleration against the individual method's at period k;
    every ``gap_every`` periods the winch drive's TPDO1 is not new for ``gap`` periods
    (late, or a stall). Returns the first period it is judged off, or None."""
    from types import SimpleNamespace as NS

    from firmware.plausibility import Plausibility
    p = Plausibility(Config())
    s = NS(winch=NS(monitor=NS(limit=1.0)))  # (the Hall length check: no winch frame here)
    for k in range(periods):
        late = gap_every and k % gap_every < gap
        inp = NS(load_cell=None, winch=None, accelerometer=object(),
                 fresh=frozenset({"ACCELEROMETER"} if late else {"ACCELEROMETER", "DRIVE_Z_STATUS"}))
        est = NS(payload_accel_by_method={"accelerometer": residual(k), "individual": 0.0}, angle_ready=True,
                 length_ok=True, cable_length_m=1.0)
        if any(r.startswith("accelerometer against") for r in p._vertical(s, inp, est)):
            return k
    return None


def test_the_accelerometer_is_not_judged_while_the_winch_acceleration_settles_after_a_stall():
    """After a gap of 3 periods or more in the winch drive's frames (a stall) its
    acceleration estimate (a held velocity differenced, then the gap's change in one
    period) settles for two blend time constants (32 periods at 5 Hz): the accelerometer
    against the model is not judged then. 3 m/s^2 off for the 25 periods after each
    4-period gap is no fault (judged, its rms is about 1.7 m/s^2, past 0.6); after
    single late frames it is (a late frame is skipped alone); 1 m/s^2 off all the time is,
    stalls or not (the residual is held over them, not forgotten); 0.5 never."""
    from firmware.plausibility import ACCEL_GAP_PERIODS
    window = round(Config().plausibility.residual_time_s / PERIOD_S)
    settling = lambda k: 3.0 if 4 <= k % 80 < 29 else 0.0  # noqa: E731
    assert _accelerometer_verdicts(settling, gap_every=80, gap=4) is None
    assert _accelerometer_verdicts(settling, gap_every=80, gap=ACCEL_GAP_PERIODS - 1) is not None
    always = _accelerometer_verdicts(lambda k: 1.0)
    assert always is not None and always < window
    assert _accelerometer_verdicts(lambda k: 1.0, gap_every=80, gap=4) is not None
    assert _accelerometer_verdicts(lambda k: 1.0, gap_every=10, gap=1) is not None
    assert _accelerometer_verdicts(lambda k: 0.5) is None
