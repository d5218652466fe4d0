"""The mode machine's decisions one at a time (firmware/modes.py), each at its edge: what
the pendant asks (edges, the dead-man, the stop button, a shutdown), what IDLE lets
through, and when a controlled stop is over. Pure: the state from ``initial_state``, the
estimates as the few numbers the machine reads. Each test pins a decision that
``make mutants`` found unpinned by the fast tests."""
import math
from types import SimpleNamespace

import pytest

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode, ModeRequest, Pendant
from firmware import modes
from firmware.config import Config, from_dict
from firmware.cycle import initial_state
from firmware.modes import PendantRequest, _next_mode, read_pendant, update_mode
from firmware.safety import F

CONFIG = Config()
M = FirmwareMode


def _pendant(deadman=1, mode=ModeRequest.NONE, float_request=0, reset=0, stop=0):
    return Pendant(deadman, int(mode), float_request, reset, stop, 0.0, 0.0)


def _req(deadman=True, mode=ModeRequest.NONE, float_on=False, reset=False, stop=False):
    return PendantRequest(deadman, int(mode), float_on, reset, stop)


@pytest.fixture(autouse=True)
def _homed(monkeypatch):
    """Every axis homed (its own tests pin homing): the machine asks ``modes.homed``."""
    monkeypatch.setattr(modes, "homed", lambda s: True)


def _state(mode, config=CONFIG):
    s = initial_state(config)
    s.mode = mode
    return s


def _est(push=0.0, v=(0.0, 0.0), mass_valid=True):
    return SimpleNamespace(operator_force_xy_N=(push, 0.0), cart_velocity_mps=v, mass_valid=mass_valid)


def _inp(shutdown=False, vz=0.0):
    dz = None if vz is None else SimpleNamespace(velocity_mps=vz)
    return SimpleNamespace(shutdown=shutdown, drive_z=dz)


# -- the pendant -----------------------------------------------------------------------------
def test_a_mode_request_acts_on_its_press_not_while_held():
    s = _state(M.IDLE)
    assert read_pendant(s, _pendant(mode=ModeRequest.COOPERATION), False).mode == ModeRequest.COOPERATION
    assert read_pendant(s, _pendant(mode=ModeRequest.COOPERATION), False).mode == ModeRequest.NONE  # held
    assert read_pendant(s, _pendant(mode=ModeRequest.NONE), False).mode == ModeRequest.NONE
    assert read_pendant(s, _pendant(mode=ModeRequest.COOPERATION), False).mode == ModeRequest.COOPERATION


def test_a_lost_pendant_forgets_the_button_so_its_return_is_a_press():
    s = _state(M.IDLE)
    read_pendant(s, _pendant(mode=ModeRequest.COOPERATION), False)
    assert read_pendant(s, None, False) == PendantRequest(False, ModeRequest.NONE, False, False, False)
    assert s.previous_request == ModeRequest.NONE
    assert read_pendant(s, _pendant(mode=ModeRequest.COOPERATION), False).mode == ModeRequest.COOPERATION


def test_without_the_dead_man_no_mode_and_no_float_are_asked():
    s = _state(M.IDLE)
    req = read_pendant(s, _pendant(deadman=0, mode=ModeRequest.AUTONOMOUS, float_request=1), False)
    assert req.mode == ModeRequest.NONE and req.float_on is False and req.deadman is False


def test_the_stop_button_is_a_stop_request():
    s = _state(M.IDLE)
    assert read_pendant(s, _pendant(stop=1), False).stop is True
    assert read_pendant(s, _pendant(stop=0), False).stop is False


def test_a_shutdown_asks_a_stop_and_nothing_else():
    s = _state(M.COOPERATION)
    req = read_pendant(s, _pendant(mode=ModeRequest.AUTONOMOUS, float_request=1), True)
    assert req == PendantRequest(True, ModeRequest.NONE, False, False, True)
    assert read_pendant(s, None, True) == PendantRequest(False, ModeRequest.NONE, False, False, True)


# -- IDLE ------------------------------------------------------------------------------------
def test_idle_takes_no_request_while_shutting_down_even_homed():
    s = _state(M.IDLE)
    assert _next_mode(s, _inp(shutdown=True), _est(), _req(mode=ModeRequest.COOPERATION), CONFIG) == M.IDLE


def test_idle_takes_no_request_while_the_stop_is_held_with_the_dead_man():
    s = _state(M.IDLE)
    assert _next_mode(s, _inp(), _est(), _req(mode=ModeRequest.COOPERATION, stop=True), CONFIG) == M.IDLE


def test_releasing_the_dead_man_cancels_a_waiting_cooperation_request():
    s = _state(M.IDLE)
    s.coop_wait = 5
    assert _next_mode(s, _inp(), _est(), _req(deadman=False), CONFIG) == M.IDLE
    assert s.coop_wait == 0 and isinstance(s.coop_wait, int)
    s.coop_wait = 5  # another request than cooperation cancels it too
    assert _next_mode(s, _inp(), _est(), _req(mode=ModeRequest.AUTONOMOUS), CONFIG) == M.AUTONOMOUS
    assert s.coop_wait == 0 and isinstance(s.coop_wait, int)


def test_a_cooperation_request_waits_for_the_hand_off_then_goes():
    start = CONFIG.cooperation.start_force_N
    s = _state(M.IDLE)
    s.start_force_N = (start + 0.1, 0.0)  # (the estimate's average: a hand held there a while)
    assert _next_mode(s, _inp(), _est(push=start + 0.1), _req(mode=ModeRequest.COOPERATION), CONFIG) == M.IDLE
    assert s.coop_wait == 1
    # the button is not pressed again: the request goes on waiting, and goes once the force is low
    assert _next_mode(s, _inp(), _est(push=start + 0.1), _req(), CONFIG) == M.IDLE and s.coop_wait == 2
    periods = 0
    while _next_mode(s, _inp(), _est(push=0.0), _req(), CONFIG) == M.IDLE:
        periods += 1
    assert s.mode == M.IDLE and s.coop_wait == 0  # (_next_mode decides, update_mode enters it)
    # the average over START_FORCE_TIME_S (25 periods): 0.7 N to 0.6 N in ln(7 / 6) of it, 3.9 periods
    assert 3 <= periods <= 5


def test_a_cooperation_request_is_judged_on_the_force_averaged_not_one_period():
    """On a light payload the estimate's noise is +-3 N: one period below start_force_N while a
    2 N offset is read (an uncommissioned Hall) is no hand off."""
    from firmware.modes import START_FORCE_TIME_S
    s = _state(M.IDLE)
    s.start_force_N = (2.0, 0.0)
    assert _next_mode(s, _inp(), _est(push=0.0), _req(mode=ModeRequest.COOPERATION), CONFIG) == M.IDLE
    assert _next_mode(s, _inp(), _est(push=2.0), _req(), CONFIG) == M.IDLE
    n = round(3 * START_FORCE_TIME_S / PERIOD_S)  # nobody there for three of its time constants
    assert any(_next_mode(s, _inp(), _est(push=0.0), _req(), CONFIG) == M.COOPERATION for _ in range(n))


def test_the_paper_law_does_not_wait_for_the_force():
    paper = from_dict({"cooperation": {"law": "paper"}})
    s = _state(M.IDLE, paper)
    assert _next_mode(s, _inp(), _est(push=20.0), _req(mode=ModeRequest.COOPERATION), paper) == M.COOPERATION


def test_a_cooperation_request_is_refused_after_its_wait():
    s = _state(M.IDLE)
    limit = round(CONFIG.cooperation.start_wait_s / PERIOD_S)
    s.coop_wait = limit - 1
    s.start_force_N = (5.0, 0.0)  # (5 N held while it waited)
    _next_mode(s, _inp(), _est(push=5.0), _req(), CONFIG)
    assert s.coop_wait == limit and s.refusal is None
    _next_mode(s, _inp(), _est(push=5.0), _req(), CONFIG)
    assert s.coop_wait == 0 and s.refusal.startswith("cooperation refused: 5.0 N on the payload")
    events = update_mode(s, _inp(), _est(push=5.0), _req(), CONFIG)
    assert events == [] and s.refusal is None  # said once, in its period


def test_update_mode_says_a_refusal_in_its_period():
    s = _state(M.IDLE)
    s.coop_wait = round(CONFIG.cooperation.start_wait_s / PERIOD_S)
    s.start_force_N = (5.0, 0.0)  # (5 N held while it waited)
    assert update_mode(s, _inp(), _est(push=5.0), _req(), CONFIG)[0].startswith("cooperation refused")


# -- the active modes and the stop -----------------------------------------------------------
def test_a_stopping_fault_stops_toward_fault_a_release_toward_idle():
    s = _state(M.COOPERATION)
    s.faults = F.SLACK_CABLE
    assert _next_mode(s, _inp(), _est(), _req(), CONFIG) == M.CONTROLLED_STOP and s.stop_target == M.FAULT
    s = _state(M.COOPERATION)
    assert _next_mode(s, _inp(), _est(), _req(deadman=False), CONFIG) == M.CONTROLLED_STOP
    assert s.stop_target == M.IDLE


def test_entering_a_mode_starts_its_count_at_zero():
    s = _state(M.IDLE)
    est = SimpleNamespace(operator_force_xy_N=(0.0, 0.0), cart_velocity_mps=(0.1, -0.2), mass_valid=True,
                          cart_position_m=(1.2, 0.7))
    update_mode(s, _inp(), est, _req(mode=ModeRequest.AUTONOMOUS), CONFIG)
    assert s.mode == M.AUTONOMOUS and s.cycles_in_mode == 0
    s.cycles_in_mode = 7
    update_mode(s, _inp(), est, _req(), CONFIG)
    assert s.cycles_in_mode == 8


STILL = CONFIG.safety.standstill_mps


@pytest.mark.parametrize("vz, v, done", [(0.0, (0.0, 0.0), True), (None, (0.0, 0.0), True),
                                         (STILL, (0.0, 0.0), False), (-0.99 * STILL, (0.0, 0.0), True),
                                         (0.0, (STILL, 0.0), False), (0.0, (0.0, -STILL), False),
                                         (0.0, (0.99 * STILL, -0.99 * STILL), True)])
def test_a_controlled_stop_ends_at_rest_of_every_axis_the_winch_included(vz, v, done):
    """At rest is every axis below [safety] standstill_mps, either way; at it is not."""
    s = _state(M.CONTROLLED_STOP)
    s.stop_target = M.IDLE
    got = _next_mode(s, _inp(vz=vz), _est(v=v), _req(), CONFIG)
    assert got == (M.IDLE if done else M.CONTROLLED_STOP)


def test_a_controlled_stop_gives_up_one_period_past_its_timeout():
    s = _state(M.CONTROLLED_STOP)
    s.stop_target = M.FAULT
    limit = round(CONFIG.safety.stop_timeout_s / PERIOD_S)
    s.cycles_in_mode = limit
    assert _next_mode(s, _inp(vz=0.5), _est(), _req(), CONFIG) == M.CONTROLLED_STOP
    s.cycles_in_mode = limit + 1
    assert _next_mode(s, _inp(vz=0.5), _est(), _req(), CONFIG) == M.FAULT


# -- the leaky bucket and the estimates' own faults (firmware/safety.py, supervision.py) -------
def test_the_error_bucket_forgets_one_error_per_leak_period_of_clean_cycles_counted_afresh():
    from firmware.safety import LeakyBucket
    b = LeakyBucket(limit=3, leak_cycles=4)
    assert b.step(3) is True and b.level == 3
    for _ in range(3):
        b.step(0)
    assert b.level == 3                                      # three clean cycles: not yet
    assert b.step(0) is False and b.level == 2               # the fourth: one error forgotten
    for _ in range(3):
        b.step(0)
    assert b.level == 2                                      # counted afresh after a leak
    b.step(0)
    assert b.level == 1
    b.step(0)
    b.step(0)
    b.step(1)                                                # an error restarts the count
    assert b.level == 2
    for _ in range(3):
        b.step(0)
    assert b.level == 2
    b.step(0)
    assert b.level == 1


def _estimates(**kw):
    base = dict(winch_disagreement=False, length_ok=True, cable_length_m=1.25, angle_disagreement=False,
                theta_rad=(0.0, 0.0), angle_ready=True, mass_kg=20.0, tension_N=196.0, mass_valid=True,
                loaded=True, theta_dot_radps=(0.0, 0.0), payload_accel_mps2=0.0, cart_accel_mps2=(0.0, 0.0),
                winch_accel_mps2=0.0, operator_force_N=0.0)
    return SimpleNamespace(**{**base, **kw})


def test_the_cable_length_range_includes_its_ends_and_each_fault_keeps_the_others():
    from firmware.inputs import CycleInputs
    from firmware.supervision import estimator_faults
    g = CONFIG.geometry
    s = _state(M.IDLE)
    inp = CycleInputs(0)
    for length in (g.cable_length_min_m, g.cable_length_max_m):
        assert estimator_faults(s, _estimates(cable_length_m=length), inp, CONFIG) == 0
    assert estimator_faults(s, _estimates(cable_length_m=g.cable_length_max_m + 1e-6), inp, CONFIG) == F.IMPLAUSIBLE_VALUE
    both = estimator_faults(s, _estimates(winch_disagreement=True, cable_length_m=g.cable_length_max_m + 0.1,
                                          angle_disagreement=True), inp, CONFIG)
    assert both == F.WINCH_DISAGREEMENT | F.IMPLAUSIBLE_VALUE | F.ENCODER_HALL_DISAGREEMENT


def _faults(s=None, config=CONFIG, lc=None, **est):
    from firmware.inputs import CycleInputs
    from firmware.supervision import estimator_faults
    s = s or _state(M.IDLE, config)
    return estimator_faults(s, _estimates(**est), CycleInputs(0, load_cell=lc), config)


def test_the_cable_angle_limit_is_on_either_axis_past_its_value_and_keeps_the_other_faults():
    from firmware.units import DEG
    lim = CONFIG.angle_sensor.angle_limit_deg * DEG
    assert _faults(theta_rad=(lim, -lim)) == 0
    assert _faults(theta_rad=(lim + 1e-6, 0.0)) == F.CABLE_ANGLE_LIMIT
    assert _faults(theta_rad=(0.0, -lim - 1e-6)) == F.CABLE_ANGLE_LIMIT
    assert _faults(theta_rad=(lim + 1e-6, 0.0), winch_disagreement=True) == F.CABLE_ANGLE_LIMIT | F.WINCH_DISAGREEMENT


def test_a_slack_cable_is_a_load_on_the_hook_and_the_tension_below_its_threshold():
    from drivers.frames import LoadCell
    s = _state(M.IDLE)
    s.mass.updates = 1
    m, slack = CONFIG.mass.unloaded_kg, CONFIG.safety.slack_tension_N
    lc = LoadCell(slack - 1.0, 0)
    assert _faults(s, lc=lc, mass_kg=m + 0.1, tension_N=slack - 1e-6) == F.SLACK_CABLE
    assert _faults(s, lc=lc, mass_kg=m, tension_N=slack - 1e-6) == 0            # nothing on the hook
    assert _faults(s, lc=lc, mass_kg=m + 0.1, tension_N=slack) == 0             # at the threshold
    assert _faults(s, lc=lc, mass_kg=m + 0.1, tension_N=slack - 1e-6, winch_disagreement=True) \
        == F.SLACK_CABLE | F.WINCH_DISAGREEMENT


def test_overload_past_the_rated_mass_with_its_margin_the_overrange_bit_and_an_impossible_tension():
    from drivers.frames import LoadCell
    from firmware.units import G
    m = CONFIG.mass
    limit = m.rating_kg * (1 + m.overload_margin)
    assert _faults(mass_kg=limit) == 0
    assert _faults(mass_kg=limit + 1e-6) == F.OVERLOAD
    assert _faults(mass_kg=limit + 1e-6, mass_valid=False) == 0
    assert _faults(mass_kg=limit + 1e-6, winch_disagreement=True) == F.OVERLOAD | F.WINCH_DISAGREEMENT
    assert _faults(lc=LoadCell(100.0, 1), winch_disagreement=True) == F.OVERLOAD | F.WINCH_DISAGREEMENT
    for a_max in (2.0, 4.0):  # m (g + 2 a_max): the elastic rope's overshoot of the winch's step
        cfg = from_dict({"limits": {"winch_acceleration_max_mps2": a_max}})
        top = limit * (G + 2.0 * a_max)
        assert _faults(config=cfg, lc=LoadCell(top - 0.01, 0)) == 0
        assert _faults(config=cfg, lc=LoadCell(top + 0.01, 0)) == F.OVERLOAD


def test_what_hangs_now_is_judged_against_the_limit_with_a_hands_margin_only_when_a_hand_may_be_on():
    from firmware.units import G
    m = CONFIG.mass
    limit = m.rating_kg * (1 + m.overload_margin)
    margin = m.payload_change_N / G

    def judged(kg, float_active=False, loaded=True, mode=M.IDLE):
        s = _state(mode)
        s.mass_watch.judged_kg, s.float_active = kg, float_active
        return _faults(s, loaded=loaded)
    assert judged(limit) == 0 and judged(limit + 1e-6) == F.OVERLOAD
    assert judged(limit + 1e-6, mode=M.STARTUP) == 0
    assert judged(limit + margin, float_active=True) == 0 and judged(limit + margin + 1e-6, float_active=True) == F.OVERLOAD
    assert judged(limit + margin, loaded=False) == 0 and judged(limit + margin + 1e-6, loaded=False) == F.OVERLOAD


def test_the_measured_acceleration_spans_the_periods_a_lost_velocity_missed_and_not_a_silence():
    from firmware.estimation.motion import AccelerationFusion
    dt = PERIOD_S
    f = AccelerationFusion(1e6, dt)  # (a corner far above: the correction is the measurement)
    f.step(0.0, 0.0)
    assert f.step(0.002, 0.0) == pytest.approx(1.0)          # 2 mm/s in one period: 1 m/s^2
    for _ in range(3):
        assert f.step(None, 0.0) == pytest.approx(1.0)       # nothing new: held
    assert f.step(0.010, 0.0) == pytest.approx(1.0)          # 8 mm/s over four periods
    for _ in range(AccelerationFusion.MAX_GAP_PERIODS):
        f.step(None, 0.0)
    assert f.step(0.5, 0.0) == pytest.approx(1.0)            # after a silence: not differenced
    assert f.step(0.5, 0.0) == pytest.approx(0.0)            # and from there on as usual


def test_the_carts_controllers_take_over_from_the_carts_only_on_entering_an_active_mode(monkeypatch):
    """Bumpless: entering cooperation or autonomous from a mode that is not active resets
    each cart's controller to the cart's estimated position and speed; a change between
    the active modes (blended instead), a stop, idle or start-up resets none."""
    est = SimpleNamespace(operator_force_xy_N=(0.0, 0.0), cart_velocity_mps=(0.1, -0.2), mass_valid=True,
                          cart_position_m=(1.2, 0.7))

    def resets(mode, req, **state):
        s = _state(mode)
        for k, v in state.items():
            setattr(s, k, v)
        calls = []
        for ax in s.carts:
            monkeypatch.setattr(ax.controller, "reset", lambda x, v, calls=calls: calls.append((x, v)))
        update_mode(s, _inp(), est, req, CONFIG)
        return s.mode, calls

    assert resets(M.IDLE, _req(mode=ModeRequest.AUTONOMOUS)) == (M.AUTONOMOUS, [(1.2, 0.1), (0.7, -0.2)])
    assert resets(M.IDLE, _req(mode=ModeRequest.COOPERATION)) == (M.COOPERATION, [(1.2, 0.1), (0.7, -0.2)])
    assert resets(M.COOPERATION, _req(mode=ModeRequest.AUTONOMOUS)) == (M.AUTONOMOUS, [])
    assert resets(M.AUTONOMOUS, _req(deadman=False)) == (M.CONTROLLED_STOP, [])
    assert resets(M.CONTROLLED_STOP, _req(), stop_target=M.IDLE, cycles_in_mode=10 ** 6) == (M.IDLE, [])  # timed out


def test_the_impossible_tension_is_an_overload_past_it_not_at_it_and_what_hangs_keeps_the_other_faults():
    from drivers.frames import LoadCell
    from firmware.units import G
    m = CONFIG.mass
    limit = m.rating_kg * (1 + m.overload_margin)
    top = limit * (G + 2.0 * CONFIG.limits.winch_acceleration_max_mps2)
    assert _faults(lc=LoadCell(top, 0)) == 0
    s = _state(M.IDLE)
    s.mass_watch.judged_kg = limit + 1.0
    assert _faults(s, winch_disagreement=True) == F.OVERLOAD | F.WINCH_DISAGREEMENT


NON_FINITE_ESTIMATES = {"theta_rad": (0.0, math.nan), "theta_dot_radps": (math.inf, 0.0),
                        "payload_accel_mps2": math.nan, "cart_accel_mps2": (0.0, -math.inf),
                        "winch_accel_mps2": math.nan}


@pytest.mark.parametrize("field", NON_FINITE_ESTIMATES)
def test_each_non_finite_estimate_alone_is_an_implausible_value_and_keeps_the_other_faults(field):
    value = NON_FINITE_ESTIMATES[field]
    extra = {"angle_ready": False} if field == "theta_rad" else {}  # (the angle limit reads theta too)
    assert _faults(**{field: value}, **extra) == F.IMPLAUSIBLE_VALUE
    assert _faults(**{field: value}, winch_disagreement=True, **extra) == F.IMPLAUSIBLE_VALUE | F.WINCH_DISAGREEMENT


def test_a_non_finite_operator_force_is_an_implausible_value_only_with_the_load_cell_heard():
    from drivers.frames import LoadCell
    assert _faults(lc=LoadCell(196.0, 0), operator_force_N=math.nan) == F.IMPLAUSIBLE_VALUE
    assert _faults(operator_force_N=math.nan) == 0


@pytest.mark.parametrize("cycles", [1, 3])
def test_persist_is_true_once_its_condition_held_its_cycles_in_a_row(cycles):
    from firmware.safety import Persist
    p = Persist(cycles)
    assert [p.step(True) for _ in range(cycles - 1)] == [False] * (cycles - 1)
    assert p.step(True) and p.step(True) and p.count == cycles + 1
    assert not p.step(False) and p.count == 0
    assert [p.step(True) for _ in range(cycles)] == [False] * (cycles - 1) + [True]


def test_the_error_bucket_is_capped_at_twice_its_limit_so_a_burst_is_forgotten_in_bounded_time():
    """A burst far past the limit fills the bucket to 2 x limit only: it stops tripping
    after limit + 1 leaks of leak_cycles clean periods, not after the burst's size."""
    from firmware.safety import LeakyBucket
    limit, leak = 5, 10
    b = LeakyBucket(limit, leak)
    assert b.step(100) and b.level == 2 * limit
    clean = [b.step(0) for _ in range((limit + 1) * leak)]
    assert clean[-2] and not clean[-1] and b.level == limit - 1
    assert LeakyBucket(limit, leak, cap=7).step(100) and LeakyBucket(limit, leak, cap=7).cap == 7
