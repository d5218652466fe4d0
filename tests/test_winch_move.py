"""Autonomous vertical moves: the pendant's target cable length, reached inside the
winch's move limits and the vertical range, no overshoot, nothing without the
dead-man, the lift inhibit, and a move given up when the mode changes.

The lockstep runs here are checked by the shared invariant checker too (conftest)."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.dbc import PERIOD_S
from firmware.config import Config
from firmware.control.limits import AxisLimits
from firmware.control.vertical import WinchMove
from hil_sim.experiments.cases import person
from hil_sim.experiments.common import CM_OFFSET_M, config, scenario
from hil_sim.lockstep import Lockstep

CFG = Config()
W, F = CFG.winch, CFG.float


def _move(limits=None) -> WinchMove:
    lim = limits or AxisLimits(CFG.limits.winch_velocity_max_mps, CFG.limits.winch_acceleration_max_mps2,
                               F.min_length_m, F.max_length_m, CFG.safety.stop_deceleration_mps2,
                               CFG.limits.reaction_time_s)
    return WinchMove(lim, W.move_speed_mps, W.move_acceleration_mps2, W.move_jerk_mps3, 0.0, PERIOD_S)


def _reference(move: WinchMove, start_m: float, target_m: float, seconds: float):
    """The move's reference alone (an ideal winch follows it: no feedback)."""
    move.reset(start_m, 0.0)
    length, speed, accel = [], [], []
    for _ in range(round(seconds / PERIOD_S)):
        move.step(target_m, move.length_m)
        length.append(move.length_m)
        speed.append(move.speed_mps)
        accel.append(move.accel_mps2)
    return np.array(length), np.array(speed), np.array(accel)


@given(start=st.floats(F.min_length_m, F.max_length_m), target=st.floats(F.min_length_m, F.max_length_m))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_the_reference_reaches_any_target_within_its_limits_without_overshoot(start, target):
    length, speed, accel = _reference(_move(), start, target, 6.0)
    assert abs(length[-1] - target) < 1e-4 and speed[-1] == 0.0
    assert np.max(np.abs(speed)) <= W.move_speed_mps + 1e-9
    assert np.max(np.abs(accel)) <= W.move_acceleration_mps2 + 1e-9
    assert np.max(np.abs(np.diff(accel))) <= W.move_jerk_mps3 * PERIOD_S + 1e-9
    # monotone: it never passes the target and comes back (to 10 um, a fifth of the
    # drum encoder's count: the last step lands on the target exactly)
    d = np.diff(length) * math.copysign(1.0, target - start)
    assert np.min(d) >= -1e-5
    beyond = (length - target) * math.copysign(1.0, target - start)
    assert np.max(beyond) <= 1e-5


def test_a_long_move_runs_at_its_speed_and_takes_the_time_its_limits_give():
    d = 1.0
    length, speed, _ = _reference(_move(), F.min_length_m, F.min_length_m + d, 6.0)
    assert np.max(speed) == pytest.approx(W.move_speed_mps, abs=1e-3)
    arrived = np.nonzero(np.abs(length - (F.min_length_m + d)) < 0.002)[0][0] * PERIOD_S
    bound = d / W.move_speed_mps + W.move_speed_mps / W.move_acceleration_mps2  # trapezoid
    # (then the smoothing's two lags: within 2 mm after about 8.6 of their time constants)
    assert bound <= arrived <= bound + 10 * _move().tau_s


def test_a_target_outside_the_vertical_range_is_its_end_and_none_holds():
    move = _move()
    length, _, _ = _reference(move, 1.0, F.max_length_m + 1.0, 8.0)
    assert length[-1] == pytest.approx(F.max_length_m, abs=1e-6)
    length, _, _ = _reference(move, 1.0, 0.01, 8.0)  # (a target of 1 cm is below any cable)
    assert length[-1] == pytest.approx(F.min_length_m, abs=1e-6)
    length, speed, _ = _reference(move, 1.3, 0.0, 2.0)  # 0: none
    assert np.all(length == 1.3) and np.all(speed == 0.0)


@pytest.mark.parametrize("start,speed", [(F.max_length_m + 0.95, 0.0), (F.min_length_m - 0.1, 0.0),
                                         (F.max_length_m + 0.5, 0.2), (F.max_length_m + 0.5, -0.2),
                                         (F.min_length_m - 0.05, -0.1)])
def test_with_no_target_a_cable_outside_the_vertical_range_is_not_taken_into_it(start, speed):
    """The pendant asks for no height (0): the winch holds the length it has, or, taken over
    moving, stops where it can, even outside the vertical range, and never further out than
    it was taken over at plus its stop. (Clamped into the range, a 2.7 m cable was wound up
    0.95 m at up to 0.45 m/s as autonomous began.)"""
    move = _move()
    move.reset(start, speed)
    length = []
    for _ in range(round(4.0 / PERIOD_S)):
        move.step(0.0, move.length_m)
        length.append(move.length_m)
    length = np.array(length)
    stop = speed * abs(speed) / (2.0 * W.move_acceleration_mps2)
    assert length[-1] == pytest.approx(start + stop, abs=0.02 + 2.2 * abs(speed) * move.tau_s)
    # one way only: it does not turn back towards the range
    d = np.diff(length) * (1.0 if speed >= 0.0 else -1.0)
    assert np.min(d) >= -1e-6  # (a micrometre: the lags' rounding)


def test_autonomous_on_a_cable_beyond_the_vertical_range_holds_it():
    """Lockstep: autonomous on a 2.7 m cable with no height asked for leaves the winch still."""
    ls, rec, t, cable, z = _cable_run(F.max_length_m + 0.95, 4.0, [], auto_at=0.8)
    assert np.max(np.abs(z)) < 0.001  # (the length's error fed back: micrometres a second)
    assert np.ptp(cable) < 0.002


def test_the_length_error_is_fed_back():
    move = WinchMove(_move().limits, W.move_speed_mps, W.move_acceleration_mps2, W.move_jerk_mps3,
                     W.move_position_gain_per_s, PERIOD_S)
    move.reset(1.2, 0.0)
    # at rest on its target, the cable 2 cm short (pulled up): it pays out at gain x error
    assert move.step(1.2, 1.18) == pytest.approx(W.move_position_gain_per_s * 0.02)
    assert move.step(1.2, 1.22) == pytest.approx(-W.move_position_gain_per_s * 0.02)


def _autonomous(events, seconds, faults=(), mass_kg=45.0):
    scn = scenario("vmove", 1.25, seconds, 3, payload={"mass_kg": mass_kg}, faults=list(faults),
                   pendant_events=[{"at_s": 0.8, "mode": "autonomous"}, *events])
    ls = Lockstep(scn, config())
    rec = ls.run(seconds)
    t = np.array([r["t_s"] for r in rec.truth])
    cable = np.array([r["length_m"] for r in rec.truth]) - CM_OFFSET_M
    return ls, rec, t, cable


@pytest.mark.parametrize("target", [0.9, 1.6])
def test_the_crane_takes_the_payload_to_the_pendants_height(target):
    ls, rec, t, cable = _autonomous([{"at_s": 2.0, "target_length_m": target}], 7.0)
    start = cable[0]
    assert abs(cable[-1] - target) < 0.002
    beyond = (cable - target) * math.copysign(1.0, target - start)
    assert np.max(beyond) < 0.003  # no overshoot worth the name
    rate = np.array([r["length_rate_mps"] for r in rec.truth])
    assert 0.9 * W.move_speed_mps < np.max(np.abs(rate)) < 1.2 * W.move_speed_mps
    assert abs(cable[np.searchsorted(t, 1.9)] - start) < 1e-3  # nothing before the target came
    assert not [e for _, e in rec.events if "fault" in e]


def test_releasing_the_deadman_stops_a_vertical_move():
    ls, rec, t, cable = _autonomous([{"at_s": 2.0, "target_length_m": 1.7},
                                     {"at_s": 2.6, "deadman": "off"}], 6.0)
    z = np.array([c[2] for c in rec.commands])
    k = np.searchsorted(t, 2.6)
    assert np.max(np.abs(z[k - 50:k])) > 0.3  # it was moving
    # stopped: the pendant's next frame (50 ms), then the stop's ramp
    ramp = round((0.05 + W.move_speed_mps / CFG.safety.stop_deceleration_mps2) / PERIOD_S) + 10
    assert np.all(z[k + ramp:] == 0.0)
    assert np.max(np.abs(z[k + ramp // 2:])) > 0.0  # (a ramp, not a step)
    assert cable[-1] < 1.7 - 0.1


@pytest.mark.parametrize("mass_kg", [45.0, 10.0])
def test_a_mode_change_gives_the_move_up_with_a_ramp(mass_kg):
    """Cooperation asked for during a vertical move: the winch ramps to rest, and the carts,
    untouched, stay (the controller's blend out of autonomous held one sample of its jittering
    acceleration: the cart backed 8-12 mm by itself as the winch stopped)."""
    ls, rec, t, cable = _autonomous([{"at_s": 2.0, "target_length_m": 1.7},
                                     {"at_s": 2.6, "mode": "cooperation"}], 6.0, mass_kg=mass_kg)
    z = np.array([c[2] for c in rec.commands])
    k = np.searchsorted(t, 2.65)
    assert np.max(np.abs(z[k - 60:k])) > 0.3
    ramp = round((0.05 + W.move_speed_mps / CFG.safety.stop_deceleration_mps2) / PERIOD_S) + 10
    assert np.all(z[k + ramp:] == 0.0)
    assert np.max(np.abs(np.diff(z))) <= CFG.limits.winch_acceleration_max_mps2 * PERIOD_S + 1e-4
    cart = np.array([[r["x_m"], r["y_m"]] for r in rec.truth])[np.searchsorted(t, 2.6):]
    assert np.ptp(cart, axis=0).max() < 0.004


def test_no_lifting_while_the_lift_is_inhibited():
    """Overload (a railed load cell) while the move lifts: the lift ends on a ramp and
    the winch never lifts again; lowering is still allowed."""
    ls, rec, t, cable = _autonomous([{"at_s": 2.0, "target_length_m": 0.8},
                                     {"at_s": 5.0, "target_length_m": 0.7}], 7.0,
                                    faults=[{"kind": "rail", "source": "LOAD_CELL", "start_s": 2.5}])
    z = np.array([c[2] for c in rec.commands])
    k = np.searchsorted(t, 2.5)
    assert np.min(z[k - 50:k]) < -0.15  # lifting when it came
    assert np.all(z[k + 200:] >= 0.0)
    assert cable[-1] > 0.8 + 0.05  # it never got there


def test_a_move_taken_over_from_a_moving_winch_goes_on_from_its_speed():
    """Autonomous mode entered while the winch moves (from float, say): the reference
    starts at that speed, no step to rest (then it brakes to its target within its limits)."""
    move = _move()
    move.reset(1.0, 0.3)
    speeds = []
    for _ in range(round(3.0 / PERIOD_S)):
        move.step(1.5, move.length_m)
        speeds.append(move.speed_mps)
    speeds = np.array(speeds)
    assert abs(speeds[0] - 0.3) < W.move_acceleration_mps2 * PERIOD_S + 1e-9
    assert np.max(np.abs(np.diff(speeds))) <= W.move_acceleration_mps2 * PERIOD_S + 1e-9
    assert move.length_m == pytest.approx(1.5, abs=0.002)


def _cable_run(start_cable_m, seconds, events, faults=(), cfg_over=None, auto_at=0.8, operator=()):
    pre = [{"at_s": auto_at, "mode": "autonomous"}] if auto_at is not None else []
    scn = scenario("vmove", start_cable_m + CM_OFFSET_M, seconds, 3, faults=list(faults), operator=list(operator),
                   pendant_events=[*pre, *events])
    ls = Lockstep(scn, config(cfg_over))
    rec = ls.run(seconds)
    t = np.array([r["t_s"] for r in rec.truth])
    cable = np.array([r["length_m"] for r in rec.truth]) - CM_OFFSET_M
    z = np.array([c[2] for c in rec.commands])
    return ls, rec, t, cable, z


@pytest.mark.parametrize("fault", [{"kind": "stuck", "source": "WINCH_SENSOR", "start_s": 4.2},
                                   {"kind": "drive_stall", "source": "Z", "start_s": 2.6}])
def test_a_frozen_length_or_a_stalled_drive_is_not_chased_past_the_move_speed(fault):
    """(The length's error fed back would have driven the command to 0.58 m/s and the
    cable 12 mm past the range before the fault was detected.)"""
    ls, rec, t, cable, z = _cable_run(0.8, 7.0, [{"at_s": 2.0, "target_length_m": 1.75}], [fault])
    assert np.max(np.abs(z)) <= W.move_speed_mps + 1e-9
    assert F.min_length_m - 0.002 <= cable.min() and cable.max() <= F.max_length_m + 0.002


@pytest.mark.parametrize("speed", [0.2, -0.2])
def test_taken_over_moving_with_no_target_it_stops_where_it_can_and_holds(speed):
    """Float to autonomous while the person moves the load, no target sent: the winch
    brakes and holds where it stopped; it does not go back to where it was taken over."""
    events = [{"at_s": 0.8, "mode": "cooperation"}, {"at_s": 1.6, "float_on": "on"},
              {"at_s": 3.0, "mode": "autonomous", "float_on": "off"}]
    ls, rec, t, cable, z = _cable_run(1.2, 7.0, events, auto_at=None,
                                      operator=[person("z", speed, 2.0, 1.2, max_force_N=60.0)])
    k = np.searchsorted(t, 3.0)
    after = cable[k:]
    furthest = after.min() if speed > 0 else after.max()  # (+ speed: lifting, the cable shortens)
    assert abs(after[-1] - furthest) < 0.002
    assert abs(after[-1] - after[0]) > 0.005  # it did move on a little while braking


def test_the_target_withdrawn_mid_move_stops_it_where_it_can():
    ls, rec, t, cable, z = _cable_run(0.8, 6.0, [{"at_s": 2.0, "target_length_m": 1.75},
                                                 {"at_s": 2.9, "target_length_m": 0.0}])
    k = np.searchsorted(t, 2.9)
    v = W.move_speed_mps
    braking = v * v / (2 * W.move_acceleration_mps2) + 2 * v * _move().tau_s + 0.05 * v  # + a pendant period
    assert cable[k] < cable[-1] <= cable[k] + braking + 0.01
    assert abs(cable[-1] - cable[np.searchsorted(t, 4.5)]) < 0.001  # and holds


@pytest.mark.parametrize("over", [{"move_jerk_mps3": 1000.0},
                                  {"move_speed_mps": 1.6, "move_acceleration_mps2": 20.0, "move_jerk_mps3": 1000.0,
                                   "move_position_gain_per_s": 50.0}])
def test_the_fastest_move_settings_allowed_still_keep_to_the_vertical_range(over):
    ls, rec, t, cable, z = _cable_run(0.8, 6.0, [{"at_s": 2.0, "target_length_m": 1.75}], cfg_over={"winch": over})
    assert cable.max() <= F.max_length_m + 0.001
    assert not ls.violations
