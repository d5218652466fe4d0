"""Limits as properties every axis inherits: no command beyond a limit, never a
speed that cannot stop before a wall (opendbc-style boundary sweeps)."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.config import Config
from firmware.control.limits import AxisLimits, limit_velocity, ramp_to_zero

DT = 0.002
_c = Config()
AXES = {
    "x": AxisLimits(_c.limits.velocity_max_mps, _c.limits.acceleration_max_mps2,
                    _c.limits.wall_margin_m, _c.geometry.workspace_x_m - _c.limits.wall_margin_m),
    "y": AxisLimits(_c.limits.velocity_max_mps, _c.limits.acceleration_max_mps2,
                    _c.limits.wall_margin_m, _c.geometry.workspace_y_m - _c.limits.wall_margin_m),
    "winch": AxisLimits(_c.limits.winch_velocity_max_mps, _c.limits.winch_acceleration_max_mps2,
                        _c.float.min_length_m, _c.float.max_length_m),
}

speeds = st.floats(-5.0, 5.0, allow_nan=False)
requests = st.one_of(speeds, st.sampled_from([math.nan, math.inf, -math.inf, 1e9, -1e9]))


def _stoppable(v, pos, lim):
    """Distance to stop at a_max does not reach past the wall ahead."""
    stop = v * v / (2 * lim.a_max_mps2)
    if v > 0:
        return pos + stop <= max(lim.upper_m, pos) + 1e-9
    if v < 0:
        return pos - stop >= min(lim.lower_m, pos) - 1e-9
    return True


@pytest.mark.parametrize("axis", AXES)
@settings(max_examples=400, deadline=None)
@given(request=requests, previous=speeds, frac=st.floats(-0.2, 1.2))
def test_no_command_beyond_a_limit(axis, request, previous, frac):
    lim = AXES[axis]
    pos = lim.lower_m + frac * (lim.upper_m - lim.lower_m)
    v = limit_velocity(request, previous, pos, lim, DT)
    assert math.isfinite(v)
    assert abs(v) <= lim.v_max_mps + 1e-12
    assert _stoppable(v, pos, lim)
    # outside a wall, nothing goes further out
    if pos >= lim.upper_m:
        assert v <= 0.0
    if pos <= lim.lower_m:
        assert v >= 0.0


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
