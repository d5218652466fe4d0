"""Limits as properties every axis inherits: no command beyond a limit, never a
speed that cannot stop before a wall (opendbc-style boundary sweeps)."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.config import Config
from firmware.control.limits import limit_velocity, ramp_to_zero, stop_step
from firmware.cycle import initial_state

DT = 0.002
_c = Config()
_state = initial_state(_c)
#: the limits as the firmware builds them: braking at the stop deceleration, after the reaction time
AXES = {"x": _state.carts[0].limits, "y": _state.carts[1].limits, "winch": _state.winch.limits}

speeds = st.floats(-5.0, 5.0, allow_nan=False)
requests = st.one_of(speeds, st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9]))


def _stoppable(v, pos, lim):
    """A stop at the braking deceleration, begun after the reaction time, ends
    before the wall ahead."""
    stop = v * v / (2 * lim.brake_mps2) + abs(v) * (lim.reaction_s + DT / 2)
    if v > 0:
        return pos + stop <= max(lim.upper_m, pos) + 1e-9
    if v < 0:
        return pos - stop >= min(lim.lower_m, pos) - 1e-9
    return True


def test_the_wall_curve_brakes_as_the_stop_does():
    """The curve assumes the controlled stop's deceleration (not the larger
    acceleration limit) and the configured reaction time."""
    for lim in AXES.values():
        assert lim.brake_mps2 == min(_c.safety.stop_deceleration_mps2, lim.a_max_mps2)
        assert lim.reaction_s == _c.limits.reaction_time_s
    lim = AXES["x"]
    d = 0.3
    v = lim.stopping_speed(d, DT)
    assert _stoppable(v, lim.upper_m - d, lim)
    assert not _stoppable(v * 1.01, lim.upper_m - d, lim)


@pytest.mark.parametrize("axis", AXES)
@settings(max_examples=400, deadline=None)
@given(request=requests, previous=speeds, frac=st.floats(-0.2, 1.2))
def test_no_command_beyond_a_limit(axis, request, previous, frac):
    """From any command the firmware could have sent (within the speed limit and
    the wall curve), the next is within every limit."""
    lim = AXES[axis]
    pos = lim.lower_m + frac * (lim.upper_m - lim.lower_m)
    lo, hi = lim.wall_speed(pos, DT)
    previous = min(max(previous, lo), hi)
    v = limit_velocity(request, previous, pos, lim, DT)
    assert math.isfinite(v)
    assert abs(v) <= lim.v_max_mps + 1e-12
    assert abs(v - previous) <= lim.a_max_mps2 * DT + 1e-12
    assert _stoppable(v, pos, lim)
    # outside a wall, nothing goes further out
    if pos >= lim.upper_m:
        assert v <= 0.0
    if pos <= lim.lower_m:
        assert v >= 0.0


@pytest.mark.parametrize("axis", AXES)
@settings(max_examples=300, deadline=None)
@given(request=requests, previous=speeds, frac=st.floats(-0.2, 1.2))
def test_from_beyond_the_limits_back_at_the_acceleration_limit(axis, request, previous, frac):
    """From a speed beyond the wall curve (a position that jumped), the command
    brakes at the acceleration limit, never jumps; the speed limit always holds."""
    lim = AXES[axis]
    pos = lim.lower_m + frac * (lim.upper_m - lim.lower_m)
    v = limit_velocity(request, previous, pos, lim, DT)
    assert abs(v) <= lim.v_max_mps + 1e-12
    if abs(previous) <= lim.v_max_mps:
        assert abs(v - previous) <= lim.a_max_mps2 * DT + 1e-12
    lo, hi = lim.wall_speed(pos, DT)
    if previous > hi and abs(previous) <= lim.v_max_mps:
        assert v == pytest.approx(max(previous - lim.a_max_mps2 * DT, min(max(request if math.isfinite(request)
                                                                             else 0.0, lo), hi)))


@pytest.mark.parametrize("axis", AXES)
@settings(max_examples=300, deadline=None)
@given(request=speeds, previous=st.floats(-0.5, 0.5), frac=st.floats(0.3, 0.7))
def test_acceleration_limited_away_from_walls(axis, request, previous, frac):
    lim = AXES[axis]
    previous = max(-lim.v_max_mps, min(lim.v_max_mps, previous))
    pos = lim.lower_m + frac * (lim.upper_m - lim.lower_m)
    v = limit_velocity(request, previous, pos, lim, DT)
    assert abs(v - previous) <= lim.a_max_mps2 * DT + 1e-12


@pytest.mark.parametrize("axis", AXES)
def test_boundary_sweep_towards_each_wall(axis):
    """Drive flat out at each wall: the axis stops before it, never past it."""
    lim = AXES[axis]
    for direction, wall in ((1, lim.upper_m), (-1, lim.lower_m)):
        pos, v = (lim.lower_m + lim.upper_m) / 2, 0.0
        for _ in range(20000):
            v = limit_velocity(direction * 10.0, v, pos, lim, DT)
            pos += v * DT
            assert abs(v) <= lim.v_max_mps + 1e-12
        assert abs(v) < 0.01
        assert direction * (wall - pos) >= -1e-6
        assert abs(wall - pos) < 0.01  # and it got there: the wall is not far off


@pytest.mark.parametrize("v0", [-1.0, -0.3, 0.0, 0.002, 0.6, 1.0])
def test_stop_ramp(v0):
    v, steps = v0, 0
    while v != 0.0:
        nv = ramp_to_zero(v, 1.5, DT)
        assert abs(nv - v) <= 1.5 * DT + 1e-12 and abs(nv) <= abs(v) and nv * v >= 0
        v, steps = nv, steps + 1
    assert steps == math.ceil(abs(v0) / (1.5 * DT) - 1e-9)


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("v0", [0.3, 0.6, 0.9, 1.0])
def test_a_stop_near_a_wall_ends_before_it(axis, v0):
    """Flat out towards the wall, then a controlled stop (the dead-man released)
    at any moment: with a drive that lags by its reaction time, the axis comes to
    rest before the wall, and no step of the ramp exceeds the acceleration limit."""
    lim = AXES[axis]
    v0 = min(v0, lim.v_max_mps)
    tau = lim.reaction_s / 2  # a first-order drive lag well inside the reaction time
    for release_at in range(0, 4000, 37):
        pos, v, actual = (lim.lower_m + lim.upper_m) / 2, 0.0, 0.0
        for k in range(8000):
            if k < release_at:
                nv = limit_velocity(v0, v, pos, lim, DT)
            else:
                nv = stop_step(v, _c.safety.stop_deceleration_mps2, pos, lim, DT)
            assert abs(nv - v) <= lim.a_max_mps2 * DT + 1e-12
            v = nv
            actual += (v - actual) * DT / tau
            pos += actual * DT
            if k > release_at and v == 0.0 and abs(actual) < 1e-5:
                break
        # (creeping up to the wall, a lagging drive overshoots the curve's last
        # millimetre by microns: the curve is a position loop there)
        assert pos <= lim.upper_m + 1e-4, (release_at, pos)


# -- limit_commands: the last line of defence, on its own -----------------------------------
class _Axis:
    def __init__(self, commanded=0.0, v_max=1.0, a_max=2.0):
        self.velocity_max_mps, self.acceleration_max_mps2 = v_max, a_max
        self.commanded, self.commanded_accel = commanded, 0.0
        self.followed = []

    def follow(self, v):
        self.followed.append(v)


def _limited(previous, request, enabled=True, dt=0.002):
    from firmware.control.limits import limit_commands
    ax = _Axis(previous)
    cmds = [request]
    flag = limit_commands([ax], cmds, dt, enabled)
    return ax, flag


@pytest.mark.parametrize("previous, asked, sent", [
    (0.999, 1.5, 1.0), (-0.999, -1.5, -1.0),          # the speed limit, either way
    (0.2, 0.9, 0.2 + 2.0 * 0.002), (0.2, -0.9, 0.2 - 2.0 * 0.002),  # the acceleration limit, either way
    (0.2, 0.2 + 2.0 * 0.002, 0.2 + 2.0 * 0.002), (0.5, 0.5, 0.5)])  # within both: as asked
def test_limit_commands_holds_speed_and_acceleration_and_the_controller_follows_what_was_sent(previous, asked, sent):
    ax, flag = _limited(previous, asked)
    assert flag is False
    assert ax.commanded == pytest.approx(sent, abs=1e-12)
    assert ax.commanded_accel == pytest.approx((sent - previous) / 0.002, rel=1e-9)
    assert ax.followed == ([] if sent == asked else [pytest.approx(sent, abs=1e-12)])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_limit_commands_takes_a_non_finite_command_for_zero_and_says_so(bad):
    ax, flag = _limited(0.3, bad)
    assert flag is True
    assert ax.commanded == pytest.approx(0.3 - 2.0 * 0.002, abs=1e-12)  # toward 0, at the acceleration limit
    ax, flag = _limited(0.0, bad)
    assert flag is True and ax.commanded == 0.0


def test_limit_commands_sends_zero_to_disabled_drives_and_records_the_change():
    ax, flag = _limited(0.4, 0.4, enabled=False)
    assert flag is False and ax.commanded == 0.0 and ax.commanded_accel == pytest.approx(-0.4 / 0.002)


def test_the_wall_curve_brakes_at_the_stops_deceleration_never_above_the_acceleration_limit():
    """AxisLimits' braking deceleration: the one given (the controlled stop's); none given,
    the acceleration limit; more than the acceleration limit, the limit. The wall curve's
    speed at a distance is the ramp's at that deceleration."""
    from firmware.control.limits import AxisLimits
    assert AxisLimits(1.0, 2.0, 0.05, 3.25, 1.5).brake_mps2 == 1.5
    assert AxisLimits(1.0, 2.0, 0.05, 3.25).brake_mps2 == 2.0
    assert AxisLimits(1.0, 2.0, 0.05, 3.25, 3.0).brake_mps2 == 2.0
    lim = AxisLimits(1.0, 2.0, 0.05, 3.25, 1.5, reaction_s=0.01)
    d, dt = 0.2, 0.002
    c = 0.01 + 0.5 * dt
    assert lim.stopping_speed(d, dt) == pytest.approx(1.5 * (math.sqrt(c * c + 2 * d / 1.5) - c), rel=1e-12)


def test_a_stop_past_its_wall_curve_brakes_at_the_acceleration_limit_not_harder():
    """A stop begun late (or on a position that jumped) is above the wall curve: it brakes
    harder than its ramp, at the acceleration limit exactly, never more (the drive could
    not, and the command would step)."""
    from firmware.control.limits import AxisLimits
    lim = AxisLimits(1.0, 2.0, 0.05, 3.25, 1.5)
    dt = 0.002
    assert stop_step(0.8, 1.5, 3.30, lim, dt) == pytest.approx(0.8 - 2.0 * dt, abs=1e-12)   # past the wall
    assert stop_step(-0.8, 1.5, 0.0, lim, dt) == pytest.approx(-0.8 + 2.0 * dt, abs=1e-12)
    assert stop_step(0.8, 1.5, 1.65, lim, dt) == pytest.approx(0.8 - 1.5 * dt, abs=1e-12)   # mid-way: the ramp


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_request_is_taken_for_zero_by_the_limits(bad):
    from firmware.control.limits import AxisLimits
    lim = AxisLimits(1.0, 2.0, 0.05, 3.25, 1.5)
    assert limit_velocity(bad, 0.0, 1.65, lim, 0.002) == 0.0
    assert limit_velocity(bad, 0.5, 1.65, lim, 0.002) == pytest.approx(0.5 - 2.0 * 0.002, abs=1e-12)
