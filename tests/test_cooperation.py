"""Cooperation by intent (``cooperation.law = "intent"``): the operator's force from the
cable dynamics, an admittance on it, a stop to rest after a release. Lockstep runs on
the simulator with its datasheet sensors, commissioned as a site would (seeded)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.control.cooperation import STOP_ACCEL_SHARE, CooperationAdmittance, cart_flies, flyable_stop_time, stop_plan
from firmware.estimation.intent import IntentObserver, PayloadTrack
from firmware.units import G
from hil_sim.experiments import common
from hil_sim.lockstep import Lockstep

INTENT = {"cooperation": {"law": "intent"}}
DT = 0.002


def _run(length_m, operator, seconds, mass_kg=45.0, x0=0.6, seed=5):
    scn = common.scenario("coop", length_m, seconds, seed, payload={"mass_kg": mass_kg},
                          gantry={"x_m": x0}, operator=operator,
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}])
    return common.run(scn, common.config(INTENT))


def _after(tr, t0):
    return tr.t >= t0


def _smoothed(v, n=100):  # 0.2 s average: the cart's jitter is not motion
    return np.convolve(v, np.ones(n) / n, mode="same")


def test_observer_sees_a_push_and_not_a_free_swing():
    """The pendulum L th'' = -g th - u + f: a free swing gives f^ = 0, a steady push f."""
    L, obs = 1.25, IntentObserver(1.0, DT, 1.25)
    th, rate = 3 * math.pi / 180, 0.0
    worst = 0.0
    for k in range(int(10 / DT)):  # free swing, cart still
        rate += DT * (-G * th / L)
        th += DT * rate
        f = obs.step(th, 0.0, L)
        if k > 2 / DT:
            worst = max(worst, abs(f))
    assert worst < 0.02 * G * 3 * math.pi / 180  # under 2 % of the swing's g theta
    f_push = 0.2  # m/s^2: 9 N on 45 kg, the cable held at f / g
    obs.reset(0.0)
    for _ in range(int(6 / DT)):
        f = obs.step(f_push / G, 0.0, L)
    assert f == pytest.approx(f_push, rel=0.01)


def test_without_an_angle_the_observer_runs_on_its_model():
    """A period with no fresh angle (the encoder's frame late or lost): the observer is not
    corrected, it runs on its model, so a free swing goes on as the pendulum does and the force
    it holds stays (fed a held angle instead, the swing's speed would read as a force)."""
    L, obs = 2.0, IntentObserver(2.0, DT, 2.0)
    th, rate = 2 * math.pi / 180, 0.0
    for _ in range(int(8 / DT)):  # a free swing, with a steady push of 0.1 m/s^2 on it
        rate += DT * (-G * th + 0.1) / L
        th += DT * rate
        obs.step(th, 0.0, L)
    f_before = obs.force_mps2
    assert f_before == pytest.approx(0.1, abs=0.01)
    for _ in range(25):  # 50 ms without an angle
        rate += DT * (-G * th + 0.1) / L
        th += DT * rate
        obs.step(None, 0.0, L)
    assert obs.force_mps2 == f_before
    assert obs.theta == pytest.approx(th, abs=2e-4)  # the swing at up to 0.1 rad/s: 5 mrad in 50 ms
    held = IntentObserver(2.0, DT, 2.0)
    th2, rate2 = 2 * math.pi / 180, 0.0
    for _ in range(int(8 / DT)):
        rate2 += DT * (-G * th2 + 0.1) / L
        th2 += DT * rate2
        held.step(th2, 0.0, L)
    frozen = th2
    for _ in range(25):
        held.step(frozen, 0.0, L)
    assert abs(held.force_mps2 - 0.1) > 5 * abs(obs.force_mps2 - 0.1)


@pytest.mark.parametrize("prefilter_hz", [4.0, 0.0])
def test_a_prefiltered_observer_reads_no_force_into_the_carts_acceleration(prefilter_hz):
    """The prefilter takes the cart acceleration as it takes the angle: the filtered signals obey
    the same pendulum, so a cart moving the cable about with nobody pushing gives f^ = 0 (on the
    angle alone the late angle against the acceleration on time reads as a force), and a shove
    is seen whole, not followed by an estimate falling past zero."""
    L, obs = 2.5, IntentObserver(3.0, DT, 2.5, prefilter_hz)
    th = rate = 0.0
    worst = 0.0
    for k in range(int(8 / DT)):  # the cart driven back and forth at 0.5 Hz, 0.5 m/s^2
        u = 0.5 * math.sin(math.pi * k * DT)
        rate += DT * (-G * th - u) / L
        th += DT * rate
        f = obs.step(th, u, L)
        if k > 2 / DT:
            worst = max(worst, abs(f))
    # m/s^2: 0.45 N on 45 kg, the observer's Euler step against this integration's, with the
    # prefilter or without (the angle alone filtered read 0.11 m/s^2, 4.9 N)
    assert worst < 0.012
    obs = IntentObserver(3.0, DT, 2.5, prefilter_hz)
    th = rate = 0.0
    fs = []
    for k in range(int(3 / DT)):  # 16 N s on 45 kg in 0.2 s, the cart still
        f_true = 80.0 / 45.0 if k * DT < 0.2 else 0.0
        rate += DT * (-G * th + f_true) / L
        th += DT * rate
        fs.append(obs.step(th, 0.0, L))
    assert sum(fs) * DT == pytest.approx(16.0 / 45.0, rel=0.02)   # the shove's impulse, whole
    assert min(fs) > -0.01 * max(fs)                              # and nothing the other way


@pytest.mark.parametrize("v0,a0,length_m", [(0.3, -1.5, 2.8), (0.2, -0.3, 1.25), (-0.4, 2.0, 2.0), (0.5, -0.05, 2.5),
                                            (0.05, -3.0, 2.0)])
def test_a_stop_from_a_payload_braking_already_does_not_reverse_it(v0, a0, length_m):
    """A light payload's lean brakes it hard the moment he lets go (g theta: 1.5 m/s^2 at 9 deg):
    the minimum-jerk stop from there in 2.5 sqrt(L/g) would carry it past rest and back (by 46 %
    of v0 from 0.3 m/s at 2.8 m). It is planned shorter where it has to be, one way throughout,
    but not shorter than 0.5 sqrt(L/g) (the last case: a few cm/s braked hard, the cart would
    be asked for a step). Within that, it is 5 % longer than the shortest the cart under it can
    fly: one way (its speed p_dot + (L/g) p_ddd) and within its 2 m/s^2 (its acceleration
    p_dd + (L/g) p_dddd)."""
    adm = CooperationAdmittance(22.0, 0.8, 2.5, 1.2, 1.0, DT, release_time_s=0.2)
    adm.reset(v0)
    adm.step(0.0, 10.0, length_m, -1.0, 1.0, (v0, a0, 0.0))
    for _ in range(round(0.2 / DT)):
        adm.step(0.0, 10.0, length_m, -1.0, 1.0, (v0, a0, 0.0))
    assert adm.stopping
    natural, shortest = 2.5 * math.sqrt(length_m / G), 0.5 * math.sqrt(length_m / G)
    one_way = 2.5 * abs(v0) / abs(a0)
    longest = max(min(natural, one_way), shortest)
    T = adm._duration
    lo = min(max(shortest, 1.875 * abs(v0) / 0.8), longest)
    assert lo - 1e-9 <= T <= longest + 1e-9
    lag = length_m / G
    if T < longest - 1e-9:
        cap = STOP_ACCEL_SHARE * 2.0  # (the admittance's default acceleration limit, the shipped one)
        assert cart_flies(v0, a0, 0.0, T, lag, cap)
        if T > lo * 1.0001:  # the shortest, 5 % longer: 5 % shorter it flies, a little more it cannot
            assert cart_flies(v0, a0, 0.0, T / 1.05, lag, cap)
            assert not cart_flies(v0, a0, 0.0, 0.99 * T / 1.05, lag, cap)
    speeds = []
    while adm.stopping:
        speeds.append(adm.step(0.0, 10.0, length_m, -1.0, 1.0, (0.0, 0.0, 0.0))[0])
    assert speeds[-1] == 0.0
    if one_way >= shortest:
        assert all(s * v0 >= -1e-12 for s in speeds)


@settings(max_examples=200, deadline=None)
@given(v0=st.floats(0.02, 1.0), a0=st.floats(-3.0, 3.0), j0=st.floats(-10.0, 10.0), length_m=st.floats(0.8, 2.8),
       sign=st.sampled_from([1.0, -1.0]))
def test_a_shortened_stop_is_one_the_cart_can_fly(v0, a0, j0, length_m, sign):
    """Whatever the payload's state, the stop's time lies in its bounds, and where it is shorter
    than the longest allowed, the cart's planned speed keeps one sign and its acceleration stays
    within the share of its limit asked (checked here on 400 points of all but the plan's last
    24th, where the search does not look: the step its free snap ends on; the search uses 24;
    within 1 % of v0 and of the limit)."""
    v0, a0, j0 = sign * v0, sign * a0, sign * j0
    lag, lo, hi = length_m / G, 0.5 * math.sqrt(length_m / G), 2.5 * math.sqrt(length_m / G)
    T = flyable_stop_time(v0, a0, j0, lo, hi, lag, 1.5)
    assert lo <= T <= hi * (1 + 1e-12)
    if T < hi:
        c = stop_plan(v0, a0, j0, T)
        for k in range(384):
            tau = k / 400
            v = sum(c[n] * tau ** n for n in range(6))
            a = sum(n * c[n] * tau ** (n - 1) for n in range(1, 6)) / T
            jerk = sum(n * (n - 1) * c[n] * tau ** (n - 2) for n in range(2, 6)) / T ** 2
            snap = sum(n * (n - 1) * (n - 2) * c[n] * tau ** (n - 3) for n in range(3, 6)) / T ** 3
            assert sign * (v + lag * jerk) >= -0.01 * abs(v0), (tau, v, jerk)
            assert abs(a + lag * snap) <= 1.01 * 1.5, (tau, a, snap)


@pytest.mark.parametrize("length_m,seed", [(2.5, 1), (1.2, 2), (0.8, 3)])
def test_the_payload_track_gives_its_state_after_a_shove_where_the_observer_lags(length_m, seed):
    """A shove (80 N for 0.2 s on 45 kg) with the cart chasing the payload: 0.3 s after it, the
    payload's speed fitted to its positions (cart position and angle, 0.04 deg of noise) is within
    5 mm/s of the truth, its acceleration and jerk within 0.05 m/s^2 and 0.25 m/s^3; the 1 Hz
    observer's rate, its force state still holding the shove, is tens of mm/s off."""
    rng = np.random.default_rng(seed)
    L, track, obs = length_m, PayloadTrack(0.2, DT), IntentObserver(1.0, DT, length_m)
    x = v = th = rate = 0.0
    for k in range(int(2.5 / DT)):
        t = k * DT
        u = 1.5 * math.sin(math.pi * t / 1.2) if t < 1.2 else 0.0  # the cart chasing, then at speed
        f = 80.0 / 45.0 if t < 0.2 else 0.0
        rate += DT * (-G * math.sin(th) - u * math.cos(th) + f * math.cos(th)) / L
        th += DT * rate
        v += DT * u
        x += DT * v
        meas = th + rng.normal(0.0, 0.04 * math.pi / 180)
        track.step(x, meas, L)
        obs.step(meas, u, L)
        if abs(t - 0.5) < DT / 2:
            p_speed = v + L * math.cos(th) * rate
            p_acc = -G * math.tan(th) + 0.0  # (no hand on it)
            p_jerk = -G * rate
            est_v, est_a, est_j = track.state(v, L)
            assert est_v == pytest.approx(p_speed, abs=0.005)
            assert est_a == pytest.approx(p_acc, abs=0.05)
            assert est_j == pytest.approx(p_jerk, abs=0.25)
            assert abs((v + L * obs.rate) - p_speed) > 0.02
    assert track.ready
    track.reset()
    assert not track.ready


def test_the_admittance_stops_following_a_push_the_faster_estimate_says_has_ended():
    """The first estimate (1 Hz) still reads a shove half a second after it ended; where the faster
    one's mean over release_time_s reads less than release_ratio of it, the admittance follows that
    mean (not the first estimate's ghost), and 0 where it is the other way. A steady push that both
    read alike is followed on the first: no bias from the faster one's noise."""
    def run(first, fast, seconds=0.6):
        adm = CooperationAdmittance(22.0, 0.8, 2.5, 1.2, 1.0, DT, release_time_s=0.2, repush_force_N=3.0,
                                    release_ratio=0.5)
        adm.reset(0.3)
        for _ in range(int(seconds / DT)):
            # (the payload slower than half of v_a: no let-go is judged, only what is followed)
            adm.step(first, 45.0, 1.25, -1.0, 1.0, (0.1, 0.0, 0.0), fast)
            assert not adm.stopping
        return adm
    ghost, followed, pulled = run(20.0, 3.0), run(20.0, 20.0), run(20.0, -3.0)
    steady, noisy = run(8.0, 8.0, 3.0), run(8.0, 5.0, 3.0)
    # the ghost of 20 N moves it as 3 N would (the window full from 0.2 s on); read by both, as 20 N
    assert ghost.velocity_mps < followed.velocity_mps - 0.05
    assert pulled.velocity_mps < ghost.velocity_mps
    assert steady.velocity_mps == pytest.approx(noisy.velocity_mps, abs=1e-12)  # 5 N is not below half of 8


def test_a_let_go_is_seen_through_an_estimate_settling_about_zero():
    """After a let-go the faster estimate crosses zero either way with its noise: its mean over
    release_time_s is what is judged, so that is a let-go (every sample below, as it was, never
    came); at a speed B v below brake_force_N no mean is a let-go (the deadband's noise moves
    v_a there: brake_force_N alone decides)."""
    adm, v = _held()
    noise = [2.5 if (k // 10) % 2 else -2.5 for k in range(round(0.3 / DT))]  # +-2.5 N at 25 Hz
    at = None
    for i, n in enumerate(noise):
        adm.step(12.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0), n)
        if adm.stopping:
            at = i * DT
            break
    assert at is not None and 0.09 <= at <= 0.11  # the mean past half of 12 N: half the window
    adm, v = _held(force_N=2.1)  # B v = 1.1 N, below brake_force_N: only it decides
    for n in noise:
        adm.step(2.1, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0), n)
        assert not adm.stopping
    # a clear pull on the first estimate is his to steer by, whatever the faster one says
    adm, v = _held()
    for _ in range(round(0.5 / DT)):
        adm.step(-3.5, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0), 0.0)
        assert not adm.stopping


def test_stop_plan_ends_at_rest_from_any_state():
    for v0, a0, j0 in ((0.6, -0.1, 0.0), (0.2, 0.3, -2.0), (-0.4, 0.0, 1.0)):
        c = stop_plan(v0, a0, j0, 1.3)
        assert c[0] == v0 and c[1] == pytest.approx(a0 * 1.3) and c[2] == pytest.approx(0.5 * j0 * 1.3 ** 2)
        assert sum(c) == pytest.approx(0.0, abs=1e-12)                                   # v(T) = 0
        assert sum(k * ck for k, ck in enumerate(c)) == pytest.approx(0.0, abs=1e-12)   # a(T) = 0
        assert sum(k * (k - 1) * ck for k, ck in enumerate(c)) == pytest.approx(0.0, abs=1e-12)  # jerk(T) = 0


def test_admittance_force_per_speed_and_release():
    adm = CooperationAdmittance(22.0, 0.8, 2.5, 1.2, 1.0, DT, release_time_s=0.2)
    for _ in range(int(20 / DT)):
        v, _ = adm.step(12.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))
    assert v == pytest.approx((12.0 - 1.0) / 22.0, rel=1e-3)  # F = F_db + B v
    for _ in range(round(0.2 / DT)):  # easing off for release_time_s: no stop yet
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert not adm.stopping
    adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert adm.stopping
    for _ in range(int(2 / DT)):
        v2, _ = adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))
    assert v2 == 0.0 and not adm.stopping


def _held(ratio=0.5, force_N=12.0, seconds=20.0):
    """An admittance held at its steady speed by ``force_N``, with the payload at that speed."""
    adm = CooperationAdmittance(22.0, 0.8, 2.5, 1.2, 1.0, DT, release_time_s=0.2, repush_force_N=3.0,
                                release_ratio=ratio)
    adm.settle_cycles = round(1.0 / DT)
    for _ in range(int(seconds / DT)):
        v, _ = adm.step(force_N, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
    return adm, v


@pytest.mark.parametrize("ratio", [0.5, 0.3])
def test_a_let_go_is_seen_when_the_force_falls_below_its_share_of_what_holds_the_speed(ratio):
    adm, v = _held(ratio)
    holding = 1.0 + 22.0 * v  # F_db + B v: 12 N
    below, above = 0.8 * ratio * holding, 1.05 * ratio * holding
    for _ in range(int(1.0 / DT)):  # eased off, not that far: no stop however long
        adm.step(above, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert not adm.stopping
    adm, v = _held(ratio)
    # that far: once its mean over release_time_s has fallen below the share, not before (the
    # window holds 12 N before it: after a fraction (1 - ratio) / (1 - 0.8 ratio) of it at the
    # speed held, a little later as the speed, and what holds it, falls meanwhile)
    n = round(0.2 / DT)
    ripe = math.ceil(n * (1 - ratio) / (1 - 0.8 * ratio))
    for _ in range(ripe):
        adm.step(below, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert not adm.stopping
    for _ in range(n - ripe):
        adm.step(below, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert adm.stopping
    # the stop goes on while the estimate falls, and is given up on a rise of repush_force_N
    # above its lowest since held for a quarter of release_time_s, not on one of less, not
    # on a shorter one, not on a pull of that size
    for f in np.linspace(below, 0.5, 50):
        adm.step(f, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
    hold = round(0.2 / DT) // 4
    for f in [0.5 + 2.9] * (3 * hold) + [0.5] + [0.5 + 3.1] * hold + [0.5] + [-(0.5 + 3.1)] * (3 * hold):
        adm.step(f, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
        assert adm.stopping
    for _ in range(hold):
        adm.step(0.5 + 3.1, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
    assert adm.stopping
    adm.step(0.5 + 3.1, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
    assert not adm.stopping


def test_a_push_from_rest_is_not_a_let_go_at_its_start():
    """At rest the estimate sits below brake_force_N for as long as nobody pushes: that is no
    let-go, or the first period a push takes v_a off zero would start a stop (and the
    settling hold after it), the push held back at every start."""
    adm = CooperationAdmittance(22.0, 0.8, 2.5, 1.2, 1.0, DT, release_time_s=0.2, repush_force_N=3.0,
                                release_ratio=0.5)
    adm.settle_cycles = round(1.0 / DT)
    for _ in range(int(2.0 / DT)):  # nobody pushing: inside the deadband, at rest
        adm.step(0.5, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))
    for f in np.linspace(1.05, 2.5, round(0.1 / DT)):  # a slow push rising through brake_force_N
        adm.step(f, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
        assert not adm.stopping
    for _ in range(int(2.0 / DT)):
        v, _ = adm.step(2.5, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
        assert not adm.stopping
    assert v == pytest.approx(1.5 / 22.0 * (1 - math.exp(-2.1 * 22.0 / 45.0)), rel=0.05)


def test_without_the_ratio_only_brake_force_is_a_let_go():
    adm, v = _held(0.0)
    for _ in range(int(1.0 / DT)):
        adm.step(2.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))  # a sixth of what holds the speed
    assert not adm.stopping


def test_a_pull_against_the_motion_is_followed_not_taken_for_a_let_go():
    """Pulling back is the operator's to steer by: the cart slows and reverses on the
    admittance, no stop plan ties it to rest meanwhile."""
    adm, v = _held()
    speeds = []
    for _ in range(int(4.0 / DT)):
        s, _ = adm.step(-6.0, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0))
        assert not adm.stopping
        speeds.append(s)
    assert speeds[-1] < -0.05  # reversed, on toward (F - F_db) / B


def test_without_the_ratio_no_settling_hold_after_a_stop():
    adm, v = _held(0.0)
    for _ in range(int(0.5 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert adm.stopping
    while adm.stopping:
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))
    s1, _ = adm.step(2.5, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))  # past the deadband: followed at once
    assert s1 > 0.0


def test_a_payload_its_own_lean_has_braked_is_not_stopped_early():
    """Easing off counts only while the payload still carries more than half the speed."""
    adm, v = _held()
    for _ in range(int(0.5 / DT)):
        adm.step(3.0, 45.0, 1.25, -1.0, 1.0, (0.45 * adm.velocity_mps, 0.0, 0.0))
    assert not adm.stopping
    adm, v = _held()
    for _ in range(int(0.5 / DT)):
        adm.step(3.0, 45.0, 1.25, -1.0, 1.0, (0.55 * adm.velocity_mps, 0.0, 0.0))
    assert adm.stopping


@pytest.mark.parametrize("residual_N", [2.5, -2.5])
def test_after_a_stop_the_cart_is_held_at_rest_while_the_estimate_settles(residual_N):
    adm, v = _held()
    for _ in range(int(0.3 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    assert adm.stopping
    while adm.stopping:
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))
    # the observer's transient, past the deadband, within repush_force_N: held at rest for the
    # settling time, then followed as any force
    speeds = [adm.step(residual_N, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))[0] for _ in range(int(1.2 / DT))]
    held = round(1.0 / DT) - 2
    assert all(s == 0.0 for s in speeds[:held])
    assert speeds[-1] * residual_N > 0.0
    adm, v = _held()
    for _ in range(int(0.3 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0))
    while adm.stopping:
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))
    # a clear push: his once it has lasted a quarter of release_time_s (not a sample's noise)
    hold = round(0.2 / DT) // 4
    speeds = [adm.step(4.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0))[0] for _ in range(hold + 1)]
    assert all(s == 0.0 for s in speeds[:hold]) and speeds[hold] > 0.0


# (the 2.5 m / 15 N release walked back 0-8 mm over seeds before the let-go was also seen as
# a force fallen below its share of the speed's: 0.2-2.4 mm over seeds 1, 2, 3, 5, 7 now)
# (seed 1 at 2.5 m after 15 N: the payload ended the stop 8-10 mm/s short of rest, the cart
# lagging the plan, and was below 5 mm/s 2.02 s after the let-go; 1.37 s with the stop's
# speed feedback in the lean)
@pytest.mark.parametrize("length_m,force_N,walk_back_m,seed", [(1.25, 6.0, 0.005, 5), (1.25, 15.0, 0.005, 5),
                                                               (2.5, 6.0, 0.005, 5), (2.5, 15.0, 0.005, 5),
                                                               (2.5, 15.0, 0.005, 1)])
def test_push_and_release_no_walk_back(length_m, force_N, walk_back_m, seed):
    tr = _run(length_m, [{"kind": "steady", "start_s": 2.0, "duration_s": 4.0, "force_x_N": force_N}], 11.0,
              x0=0.5, seed=seed)
    rel = _after(tr, 6.0)
    px, vpx = tr.truth["px_m"][rel], _smoothed(tr.truth["vpx_mps"])[rel]
    x = tr.truth["x_m"][rel]
    assert px[-1] - px[0] > 0.1                       # it went on his way, then stopped
    assert np.max(px) - px[-1] <= walk_back_m         # the payload does not walk back
    assert np.max(x) - x[-1] <= walk_back_m + 0.001   # nor the cart
    moving = np.nonzero(np.abs(vpx[:-60]) > 0.005)[0]
    # below 5 mm/s within 2 s of the release (1.46-1.97 s measured over seeds 1, 2, 3, 5, 7)
    assert len(moving) and 0.5 < tr.t[rel][moving[-1]] - 6.0 < 2.0


# (10 kg, 0.8 m walked back 5.8 mm on the ideal plant and was an expected failure; on the
# plant with friction, drive feedback in counts and the ADXL330 sample's gains it walks back
# 2.0 mm: the case sits near the bound, so it is checked, not excused)
@pytest.mark.parametrize("mass_kg,length_m,force_N", [(10.0, 0.8, 8.0),
                                                     (25.0, 1.6, 8.0), (45.0, 2.8, 8.0),
                                                     (10.0, 2.0, 5.0),
                                                     (12.0, 2.0, 10.0), (10.0, 1.25, 5.0)])
def test_push_release_over_payloads_and_lengths(mass_kg, length_m, force_N):
    """(A light payload leans its cable further per newton and swings back sooner after a
    release: its force observer runs faster, observer_mass_kg.)"""
    tr = _run(length_m, [{"kind": "steady", "start_s": 2.0, "duration_s": 3.0, "force_x_N": force_N}], 10.0,
              mass_kg, x0=0.5)
    rel = _after(tr, 5.0)
    px, x = tr.truth["px_m"][rel], tr.truth["x_m"][rel]
    assert px[-1] - tr.truth["px_m"][int(2.0 / DT)] > 0.1  # it went his way
    assert np.max(px) - px[-1] <= 0.005 and np.max(x) - x[-1] <= 0.005
    assert np.max(np.abs(tr.truth["theta1_rad"][tr.t > 9.0])) < 0.25 * math.pi / 180


@pytest.mark.parametrize("length_m,mass_kg,pull_s", [(1.25, 45.0, 0.8), (2.5, 45.0, 0.8), (1.5, 25.0, 0.6)])
def test_a_pull_to_slow_down_then_let_go_does_not_walk_back(length_m, mass_kg, pull_s):
    """15 N for 2 s, then -10 N to slow down, then let go. The faster estimate's mean passes
    through the eased band on its way from push to pull: a let-go was judged 0.3 s into the pull,
    the cart stopped under a payload he went on pulling back, and it walked back 30-43 mm (the
    first estimate's tail then led the cart back). A clear pull on the faster mean is no let-go,
    and gives up a stop under way once held release_time_s."""
    ops = [{"kind": "steady", "start_s": 2.0, "duration_s": 2.0, "force_x_N": 15.0},
           {"kind": "steady", "start_s": 4.0, "duration_s": pull_s, "force_x_N": -10.0}]
    tr = _run(length_m, ops, 10.0, mass_kg, x0=0.5)
    rel = _after(tr, 4.0 + pull_s)
    px, x, vpx = tr.truth["px_m"][rel], tr.truth["x_m"][rel], _smoothed(tr.truth["vpx_mps"])[rel]
    assert px[-1] - tr.truth["px_m"][int(2.0 / DT)] > 0.3  # it went his way
    assert np.max(px) - px[-1] <= 0.005 and np.max(x) - x[-1] <= 0.005
    moving = np.nonzero(np.abs(vpx[:-60]) > 0.005)[0]
    assert len(moving) and tr.t[rel][moving[-1]] - (4.0 + pull_s) < 2.0


@pytest.mark.parametrize("seed", [5, 11, 1, 7])
def test_a_stop_is_not_given_up_on_the_estimates_noise(seed):
    """20 kg on 2.8 m: the estimate's noise with nobody touching is about 1 N, with single
    samples past repush_force_N either way. A stop given up on one (it was, on seeds 5 and
    11: a sample of -3.1 N) left the payload coasting on B, at rest only 3.75 s after the
    let-go. (Seeds 1 and 7: with the stop and settling hold leaning the cable by the force
    estimate itself, its noise, +-2 N on 20 kg, moved the cart in the hold and left the payload
    swinging at 5-6 mm/s, at rest 2.9 s after the let-go.)"""
    tr = _run(2.8, [{"kind": "steady", "start_s": 2.0, "duration_s": 1.2, "force_x_N": 20.0}], 8.2, 20.0,
              x0=0.3, seed=seed)
    rel = _after(tr, 3.2)
    px, x, vpx = tr.truth["px_m"][rel], tr.truth["x_m"][rel], _smoothed(tr.truth["vpx_mps"])[rel]
    assert px[-1] - px[0] > 0.2
    assert np.max(px) - px[-1] <= 0.005 and np.max(x) - x[-1] <= 0.006
    moving = np.nonzero(np.abs(vpx[:-60]) > 0.005)[0]
    assert tr.t[rel][moving[-1]] - 3.2 <= 2.0


def test_force_per_speed_does_not_depend_on_the_cable_length():
    speeds = []
    for L in (1.25, 2.5):
        tr = _run(L, [{"kind": "steady", "start_s": 2.0, "duration_s": 6.0, "force_x_N": 8.0}], 8.0, x0=0.3)
        speeds.append(float(np.mean(tr.truth["vpx_mps"][(tr.t > 7.5) & (tr.t < 8.0)])))
    expected = (8.0 - 1.0) / 22.0 * (1 - math.exp(-5.5 * 22.0 / 45.0))  # F = F_db + B v, time constant m / B
    for v in speeds:
        assert 0.85 * expected < v < 1.05 * expected, speeds
    assert abs(speeds[0] - speeds[1]) < 0.08 * expected


def test_untouched_with_calibrated_sensors_it_stays():
    tr = _run(1.25, [], 20.0)
    x = tr.truth["x_m"][_after(tr, 2.0)]
    assert abs(x[-1] - x[0]) / 18.0 <= 0.0005   # drift at most 0.5 mm/s
    assert np.max(np.abs(x - x[0])) < 0.01


def test_a_slow_push_of_2N_moves_the_payload_and_it_stays():
    tr = _run(1.25, [{"kind": "steady", "start_s": 2.0, "duration_s": 20.0, "force_x_N": 2.0}], 26.0, x0=0.5)
    px = tr.truth["px_m"]
    end_push = int(22.0 / DT)
    assert px[end_push] - px[int(2.0 / DT)] > 0.1   # his way
    assert np.max(px[end_push:]) - px[-1] <= 0.005  # and it stays where it was left


@pytest.mark.parametrize("mass_kg", [45.0, 25.0])
def test_uncommissioned_angle_zero_refuses_cooperation(mass_kg):
    """The datasheet Hall offsets (0.23 deg) read as 1.8 N on 45 kg, 1 N on 25 kg: the law
    would follow them. Cooperation is refused, said, and nothing moves."""
    scn = common.scenario("uncommissioned", 1.25, 6.0, 5, payload={"mass_kg": mass_kg},
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}])
    ls = Lockstep(scn, common.config(INTENT, calibrated=False))
    rec = ls.run(6.0)
    events = [e for _, e in rec.events]
    assert any(e.startswith("cooperation refused") and "crane-calibrate" in e for e in events), events
    assert not any("-> COOPERATION" in e for e in events)
    x = np.array([r["x_m"] for r in rec.truth])
    assert np.ptp(x) < 0.001


def test_a_light_payloads_noisy_force_estimate_does_not_let_an_uncommissioned_zero_in():
    """10 kg on 2.8 m: the force estimate's noise after homing (the 3 Hz observer settling, the
    cable's vibration) is +-3 N, and judged on one period it passed below start_force_N for a
    moment: a Hall offset of 1.15 deg (2 N) was let in and walked the untouched payload 407 mm
    in 14 s (helper-27). The request is judged on the estimate averaged over 0.05 s (the
    longer the average, the later a request waiting for a hand taken off goes)."""
    scn = common.scenario("uncommissioned", 2.8, 4.0, 3, payload={"mass_kg": 10.0}, gantry={"x_m": 1.65},
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}],
                          angle_sensor={"hall_offset1_rad": 0.02})
    rec = Lockstep(scn, common.config(INTENT, calibrated=False)).run(4.0)
    events = [e for _, e in rec.events]
    assert any(e.startswith("cooperation refused") for e in events), events
    assert not any("-> COOPERATION" in e for e in events)
    assert np.ptp([r["px_m"] for r in rec.truth]) < 0.002


def _hand_case(pendant_events, hand_until_s=4.0, seconds=4.0, over=None):
    scn = common.scenario("hand", 1.25, seconds, 5,
                          operator=[{"kind": "steady", "start_s": 0.0, "duration_s": hand_until_s, "force_x_N": 3.0}],
                          pendant_events=pendant_events)
    cfg = common.config(common.merge(INTENT, over or {}))
    rec = Lockstep(scn, cfg).run(seconds)
    return rec, cfg


def _event_time(rec, prefix):
    return next((k * DT for k, e in rec.events if e.startswith(prefix)), None)


@pytest.mark.parametrize("wait_s", [1.0, 0.4])
def test_a_hand_on_the_payload_when_cooperation_is_asked_refuses_it(wait_s):
    """3 N held on the load: the request waits [cooperation] start_wait_s for the force to
    go, then is refused with the force it saw; nothing moves, the drives are never enabled."""
    rec, cfg = _hand_case([{"at_s": 1.5, "mode": "cooperation"}], over={"cooperation": {"start_wait_s": wait_s}})
    assert cfg.cooperation.start_wait_s == wait_s
    refused = [(k * DT, float(e.split(":")[1].split("N")[0])) for k, e in rec.events
               if e.startswith("cooperation refused")]
    assert len(refused) == 1, rec.events                       # once, not every period
    at, force = refused[0]
    assert 2.4 < force < 3.6
    assert 1.5 + wait_s - 0.01 <= at <= 1.5 + wait_s + 0.01    # after the wait, not before
    assert not any("-> COOPERATION" in e for _, e in rec.events)
    assert all(v == 0.0 for c in rec.commands for v in c)      # never a command to move
    x = np.array([r["x_m"] for r in rec.truth])
    assert np.ptp(x) < 0.001


def test_a_hand_taken_off_while_cooperation_waits_starts_it():
    """The hand comes off just after the request: cooperation starts once the force
    estimate is below start_force_N (the observer takes about 0.7 s to see 3 N go on
    1.25 m), inside the wait, and no refusal is said."""
    rec, cfg = _hand_case([{"at_s": 1.5, "mode": "cooperation"}], hand_until_s=1.55)
    started = _event_time(rec, "mode: IDLE -> COOPERATION")
    assert started is not None and 1.8 < started < 1.5 + cfg.cooperation.start_wait_s, rec.events
    assert _event_time(rec, "cooperation refused") is None, rec.events


@pytest.mark.parametrize("what", ["deadman", "idle"])
def test_a_waiting_cooperation_request_ends_with_the_dead_man_or_another_request(what):
    """Released dead-man (or an idle request) while the request waits: when the hand comes
    off later, nothing starts by itself, and nothing is refused either."""
    change = {"at_s": 1.7, "deadman": "off"} if what == "deadman" else {"at_s": 1.7, "mode": "idle"}
    events = [{"at_s": 1.5, "mode": "cooperation"}, change]
    if what == "deadman":
        events.append({"at_s": 1.8, "deadman": "on"})
    rec, _ = _hand_case(events, hand_until_s=2.0)
    assert not any("-> COOPERATION" in e or e.startswith("cooperation refused") for _, e in rec.events), rec.events


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_cooperation_asked_as_soon_as_homed_starts(seed):
    """Asked in the first period of IDLE, while the force observer settles from homing
    (0.2-0.4 N here; up to the threshold on a loaded real-time bench): it starts."""
    scn = common.scenario("early", 1.25, 2.0, seed)
    idle_at = _event_time(Lockstep(scn, common.config(INTENT)).run(1.0), "mode: STARTUP -> IDLE")
    scn = common.scenario("early", 1.25, 2.0, seed, pendant_events=[{"at_s": idle_at, "mode": "cooperation"}])
    rec = Lockstep(scn, common.config(INTENT)).run(2.0)
    started = _event_time(rec, "mode: IDLE -> COOPERATION")
    assert started is not None and started < idle_at + 0.1, rec.events


@pytest.mark.parametrize("mass_kg,length_m,operator", [
    (45.0, 0.8, {"kind": "steady", "start_s": 2.0, "duration_s": 5.0, "force_x_N": 20.0}),
    (10.0, 2.8, {"kind": "steady", "start_s": 2.0, "duration_s": 5.0, "force_x_N": 20.0}),
    (25.0, 1.25, {"kind": "hold_speed", "start_s": 2.0, "duration_s": 5.0, "speed_x_mps": 0.3,
                  "gain_Nspm": 50.0, "integral_gain_Nspm_per_s": 120.0, "max_force_N": 30.0, "delay_s": 0.15})])
def test_pushed_into_a_wall_and_let_go_the_cart_stays_at_it(mass_kg, length_m, operator):
    """Pushed into the +X wall and let go: the cart does not back away (it did 0.1-1 m,
    following the swing the push left and the force the swing reads as)."""
    scn = common.scenario("wall", length_m, 16.0, 1, payload={"mass_kg": mass_kg}, gantry={"x_m": 2.3, "y_m": 1.0},
                          operator=[operator], pendant_events=[{"at_s": 0.8, "mode": "cooperation"}])
    ls = Lockstep(scn, common.config(INTENT))
    rec = ls.run(16.0)
    t = np.array([r["t_s"] for r in rec.truth])
    x = np.array([r["x_m"] for r in rec.truth])
    wall = common.config().geometry.workspace_x_m - common.config().limits.wall_margin_m
    after = x[t >= 7.0]
    assert abs(after.max() - wall) < 0.002          # it got there
    assert after.max() - after[-1] <= 0.005          # and stays
    assert np.max(np.abs(np.array([r["theta1_rad"] for r in rec.truth])[t > 14.0])) < 0.25 * math.pi / 180


def _shove(length_m, release_hz, seed=11):
    """E1's shove (80 N for 0.2 s on 45 kg) under the law by intent."""
    over = {"cooperation": {"law": "intent", "release_observer_hz": release_hz}}
    scn = common.scenario("shove", length_m, 7.0, seed, gantry={"x_m": 0.6},
                          operator=[{"kind": "impulse", "start_s": 2.0, "duration_s": 0.2, "force_x_N": 80.0}],
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}])
    tr = common.run(scn, common.config(over))
    th = np.abs(tr.truth["theta1_rad"])
    settle = tr.t[np.nonzero(th > 0.25 * math.pi / 180)[0][-1]] - 2.0
    px = tr.truth["px_m"]
    return settle, px[-1] - px[0], np.max(px) - px[-1]


@pytest.mark.parametrize("length_m", [2.5, 1.2])
def test_a_shove_is_stopped_sooner_with_the_let_go_on_the_faster_observer(length_m):
    """The 1 Hz estimate of a shove falls back below what holds the speed half a second after
    the hand is off; the 3 Hz one (prefiltered) 0.1-0.2 s after: the stop begins that much
    sooner, the payload goes less far on the shove and is still sooner (E1: 2.47 s against
    1.86 s at 2.5 m)."""
    slow, moved_slow, back_slow = _shove(length_m, 0.0)
    fast, moved_fast, back_fast = _shove(length_m, 3.0)
    assert 1.0 < fast < slow - 0.3 and fast < 2.0
    assert 0.15 < moved_fast < moved_slow - 0.02   # it went with the shove, less far
    assert back_fast <= 0.005 and back_slow <= 0.005


def test_after_a_stop_a_pull_the_first_estimate_still_reads_is_no_push():
    """The first estimate carries a pull for half a second after it has ended: with the faster
    one reading nothing, the settling hold stands; a push both read ends it."""
    adm, v = _held()
    for _ in range(int(0.3 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0), 0.0)
    while adm.stopping:
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0), 0.0)
    speeds = [adm.step(-9.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0), 0.2)[0] for _ in range(int(0.5 / DT))]
    assert all(s == 0.0 for s in speeds)
    hold = round(0.2 / DT) // 4
    speeds = [adm.step(-9.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0), -9.0)[0] for _ in range(hold + 2)]
    assert speeds[-1] < 0.0


def _adm():
    return CooperationAdmittance(22.0, 0.8, 2.5, 1.2, 1.0, DT, release_time_s=0.2, repush_force_N=3.0,
                                 release_ratio=0.5)


def test_a_push_under_way_is_followed_on_the_first_estimate_before_the_faster_mean_catches_up():
    """A push rising from rest, read alike by both estimates: the faster one's mean over
    release_time_s lags it by half that. Followed on the mean, a light payload's cart leaned to
    the first estimate while its admittance lagged, and backed away from the payload (200 mm
    walked back after a 30 N shove of 10 kg). Once the mean has caught up the rule is the one
    above: a first estimate the faster mean no longer holds up is a push that has ended."""
    def rising(adm):
        # moving from rest on a small push for release_time_s (the window full, of about 1.5 N)
        for _ in range(round(0.25 / DT)):
            adm.step(1.5, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0), 1.5)
        v = adm.velocity_mps
        assert 0.0 < v < 0.05
        adm.step(20.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0), 20.0)  # the push, read by both: mean 1.6 N
        return v, adm.velocity_mps
    v, v1 = rising(_adm())
    assert v1 - v == pytest.approx((20.0 - 1.0 - 22.0 * v) / 45.0 * DT, rel=1e-9)  # on 20 N, not the mean
    # the mean caught up once (a steady push): a first estimate of 20 N the faster one no longer
    # reads (3 N) is followed on its mean, as before
    adm = _adm()
    for _ in range(round(0.5 / DT)):
        adm.step(8.0, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0), 8.0)
    v = adm.velocity_mps
    adm.step(20.0, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0), 3.0)
    mean = (8.0 * 99 + 3.0) / 100
    assert adm.velocity_mps - v == pytest.approx((mean - 1.0 - 22.0 * v) / 45.0 * DT, rel=1e-6)
    # nor is a sample of the faster estimate's noise past release_ratio of a push that is ending
    adm = _adm()
    for _ in range(round(0.5 / DT)):
        adm.step(8.0, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0), 8.0)
    for _ in range(75):  # (the payload slower than half of v_a: no let-go judged, only what is followed)
        adm.step(8.0, 45.0, 1.25, -1.0, 1.0, (0.1 * adm.velocity_mps, 0.0, 0.0), 0.0)
    v = adm.velocity_mps
    adm.step(8.0, 45.0, 1.25, -1.0, 1.0, (0.1 * v, 0.0, 0.0), 5.0)
    assert not adm.stopping
    mean = (8.0 * 24 + 5.0) / 100
    assert adm.velocity_mps - v == pytest.approx((mean - 1.0 - 22.0 * v) / 45.0 * DT, rel=1e-6)
    # and a first estimate below repush_force_N: the mean decides from the start
    adm = _adm()
    for _ in range(round(0.25 / DT)):
        adm.step(1.2, 45.0, 1.25, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0), 1.2)
    v = adm.velocity_mps
    assert v > 0.0
    adm.step(2.9, 45.0, 1.25, -1.0, 1.0, (v, 0.0, 0.0), 2.9)
    mean = (1.2 * 99 + 2.9) / 100
    assert adm.velocity_mps - v == pytest.approx((mean - 1.0 - 22.0 * v) / 45.0 * DT, rel=1e-6)


@pytest.mark.parametrize("v0,stops", [(0.004, False), (-0.004, False), (0.008, True), (-0.02, True)])
def test_let_go_at_rest_speed_is_at_rest_with_no_stop(v0, stops):
    """The estimate's noise past the deadband moves v_a millimetres per second with nobody
    touching; a let-go from there planned a stop from the payload track's own noise and moved the
    cart by it. Below REST_SPEED_MPS it is at rest at once; faster, the stop is planned."""
    from firmware.control.cooperation import REST_SPEED_MPS
    assert abs(v0) < REST_SPEED_MPS or stops
    adm = _adm()
    adm.reset(v0)
    planned = False
    for _ in range(round(0.3 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (v0, 0.0, 0.0), 0.0)
        planned |= adm.stopping
    assert planned == stops
    if not stops:
        assert adm.velocity_mps == 0.0 and adm.accel_mps2 == 0.0


def test_the_rest_hold_latches_where_the_payload_came_to_rest_and_lets_go_when_it_moves():
    from types import SimpleNamespace

    from firmware.control import REST_HOLD_RATIO, _rest_hold
    from firmware.control.cooperation import REST_SPEED_MPS as REST
    adm = _adm()
    ax = SimpleNamespace(admittance=adm, rest_hold_m=None)
    assert _rest_hold(ax, 0.1, 1.0, (1.02, 0.1), 2.0) == 0.0 and ax.rest_hold_m is None  # moving: nothing held
    # the admittance at rest, the payload still moving (a stop's residual): not yet
    assert _rest_hold(ax, 0.0, 1.0, (1.02, 1.5 * REST), 2.0) == 0.0 and ax.rest_hold_m is None
    # both at rest: held under the payload (not where the cart is, short of it)
    k = REST_HOLD_RATIO * math.sqrt(G / 2.0)
    assert _rest_hold(ax, 0.0, 1.0, (1.02, 0.5 * REST), 2.0) == pytest.approx(k * 0.02) and ax.rest_hold_m == 1.02
    assert _rest_hold(ax, 0.0, 1.024, (1.03, 0.0), 2.0) == pytest.approx(-k * 0.004)  # back to where it was
    # a v_a the estimate's noise gives (below twice REST_SPEED_MPS) keeps the hold, and where it was
    assert _rest_hold(ax, 1.8 * REST, 1.022, (1.0, 0.0), 2.0) == pytest.approx(-k * 0.002)
    assert ax.rest_hold_m == 1.02
    assert _rest_hold(ax, -2.2 * REST, 0.99, (1.0, 0.0), 2.0) == 0.0 and ax.rest_hold_m is None  # he moves it
    # not latched in a stop (the cart is still getting there); from its end, while the estimate
    # settles, it is
    adm.reset(0.3)
    for _ in range(round(0.3 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.3, 0.0, 0.0), 0.0)
    assert adm.stopping
    assert _rest_hold(ax, 0.0, 1.0, (1.0, 0.0), 2.0) == 0.0 and ax.rest_hold_m is None
    adm.settle_cycles = 50
    while adm.stopping:
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.0, 0.0, 0.0), 0.0)
    assert adm.settling and adm.velocity_mps == 0.0
    assert _rest_hold(ax, 0.0, 1.0, (1.01, 0.0), 2.0) == pytest.approx(k * 0.01) and ax.rest_hold_m == 1.01


def _pushed(lag_s, force_N=30.0, mass_kg=10.0, seconds=0.2, length_m=2.8):
    """An admittance pushed from rest by force_N: the cart speed its lean asks (v - L lean_rate)."""
    adm = _adm()
    adm.damping_lag_s = lag_s
    carts, speeds = [], []
    for _ in range(round(seconds / DT)):
        v, _ = adm.step(force_N, mass_kg, length_m, -1.0, 1.0, (adm.velocity_mps, 0.0, 0.0), force_N)
        carts.append(v - length_m * (-adm.jerk_mps3 / G))
        speeds.append(v)
    return adm, np.array(carts), np.array(speeds)


@pytest.mark.parametrize("length_m", [1.5, 2.8])
def test_with_the_damping_lagged_the_cart_does_not_back_away_from_a_shove(length_m):
    """10 kg: the damping carried by the lean B v / (m g) at once asks the cart for
    v - L B a / (m g), 0.46 m/s backwards in a 30 N shove on 2.8 m; lagged by L B / (m g) it
    asks the lagged speed, never backwards (1.5 m), or by at most m / B (2.8 m: the admittance
    no less damped than zeta 0.5) a fifth as much; the payload runs as the person pushed it.
    The force per speed at steady speed is the same B."""
    from firmware.config import Config
    from firmware.control import _damping_lag
    cfg = Config()
    lag = _damping_lag(22.0, 10.0, length_m, cfg)
    capped = length_m * 22.0 / (10.0 * G) > 10.0 / 22.0
    assert capped == (length_m == 2.8)
    assert lag == pytest.approx(min(length_m * 22.0 / (10.0 * G), 10.0 / 22.0))
    _, at_once, _ = _pushed(0.0, length_m=length_m)
    _, lagged, speeds = _pushed(lag, length_m=length_m)
    assert at_once.min() < -0.1
    assert lagged.min() >= (0.2 * at_once.min() if capped else -1e-9) and speeds[-1] > 0.4
    # on 45 kg on 1.25 m it is short (L B / (m g) = 0.06 s): the law nearly as it was
    assert _damping_lag(22.0, 45.0, 1.25, cfg) == pytest.approx(1.25 * 22.0 / (45.0 * G))
    assert _damping_lag(22.0, 10.0, length_m, config_with(damping_lag_ratio=0.0)) == 0.0
    adm, _, _ = _pushed(lag, force_N=8.0, mass_kg=45.0, seconds=30.0, length_m=length_m)
    assert adm.velocity_mps == pytest.approx((8.0 - 1.0) / 22.0, rel=1e-3)  # F = F_db + B v
    assert adm.damped_mps == pytest.approx(adm.velocity_mps, rel=1e-6)
    # as the speed falls (a let-go) the damping is on the speed itself: the cart gains on the payload
    adm, _, _ = _pushed(lag, force_N=30.0, seconds=0.2, length_m=length_m)
    assert adm.damped_mps < adm.velocity_mps
    while adm.damped_mps != adm.velocity_mps:  # (2 N: no let-go judged, only what is followed)
        adm.step(2.0, 10.0, length_m, -1.0, 1.0, (0.1 * adm.velocity_mps, 0.0, 0.0), 2.0)
    for _ in range(10):
        v = adm.velocity_mps
        adm.step(2.0, 10.0, length_m, -1.0, 1.0, (0.1 * v, 0.0, 0.0), 2.0)
        assert not adm.stopping and adm.damped_mps == adm.velocity_mps < v
        assert adm.jerk_mps3 == pytest.approx(-22.0 * adm.accel_mps2 / 10.0)


def config_with(**cooperation):
    from firmware import config as fwconfig
    return fwconfig.from_dict({"cooperation": cooperation}, "test")


@pytest.mark.parametrize("mass_kg,length_m,offset_error_rad,seed", [
    (10.0, 0.8, 0.002, 1), (45.0, 2.8, -0.002, 2), (12.0, 2.0, 0.0, 5), (45.0, 2.8, 0.001, 1)])
def test_untouched_it_stays_over_payloads_lengths_and_a_commissioning_error(mass_kg, length_m, offset_error_rad, seed):
    """Nobody touching, a Hall offset left wrong by up to 0.11 deg at commissioning: the law
    has no position in it, and its cart crept K_theta / K_v times the angle's error (10 mm/s on
    45 kg at 2.8 m, 5.7 mm/s on 10 kg at 0.8 m); held where it came to rest, it stays."""
    from hil_sim.commissioning import COMMISSIONING_SEED, cached_overrides
    cal = cached_overrides(None, COMMISSIONING_SEED)["angle_sensor"]["x"]["hall_offset_rad"]
    over = {**INTENT, "angle_sensor": {"x": {"hall_offset_rad": cal + offset_error_rad}}}
    scn = common.scenario("coop", length_m, 14.0, seed, payload={"mass_kg": mass_kg}, gantry={"x_m": 0.6},
                          operator=[], pendant_events=[{"at_s": 0.8, "mode": "cooperation"}])
    tr = common.run(scn, common.config(over))
    x = tr.truth["x_m"][_after(tr, 2.0)]
    late = tr.truth["x_m"][_after(tr, 6.0)]
    assert abs(late[-1] - late[0]) / 8.0 <= 0.0005   # drift at most 0.5 mm/s, once held
    # and millimetres off at most (the hold's offset against the creep such an error asks,
    # taken in the first seconds: 6-7 mm on 45 kg at 2.8 m, 0.002 rad, seed 2, with the encoder
    # zero following the Hall; 30 s of it: 6.8 mm at 6 s, 6.4 at 30 s)
    assert np.ptp(x) < 0.008


@pytest.mark.parametrize("mass_kg,length_m,force_N,seed", [(10.0, 2.8, 30.0, 1), (10.0, 2.8, 30.0, 2),
                                                          (10.0, 1.5, 40.0, 5), (45.0, 2.5, 20.0, 1)])
def test_a_shove_of_a_light_payload_on_a_long_cable_does_not_walk_back(mass_kg, length_m, force_N, seed):
    """A 0.2 s shove. With the damping at once the cart backed away from the push (0.46 m/s on
    10 kg at 2.8 m), the payload ran 0.35 m ahead of it, its lean braked it to rest before the
    cart could get under it, and it swung back 250-290 mm (at rest 3 s after)."""
    tr = _run(length_m, [{"kind": "steady", "start_s": 2.0, "duration_s": 0.2, "force_x_N": force_N}], 8.0,
              mass_kg, x0=0.5, seed=seed)
    rel = _after(tr, 2.2)
    px, x, vpx = tr.truth["px_m"][rel], tr.truth["x_m"][rel], _smoothed(tr.truth["vpx_mps"])[rel]
    assert px[-1] - px[0] > 0.03                      # it went his way
    assert np.max(px) - px[-1] <= 0.005 and np.max(x) - x[-1] <= 0.006
    assert np.min(x - tr.truth["x_m"][int(2.0 / DT)]) > -0.01  # the cart never backed away from it
    moving = np.nonzero(np.abs(vpx[:-60]) > 0.005)[0]
    assert tr.t[rel][moving[-1]] - 2.2 < 2.0


def test_in_a_stop_the_lean_brakes_the_payloads_speed_error():
    """In a stop (and held after it) the lean is theta_eq = (f_rest - a_a + k (p' - v_a)) / g,
    k = STOP_SPEED_RATIO sqrt(g/L): a payload faster than the plan is leaned back harder;
    pushed (no stop) the lean is the force's alone."""
    from types import SimpleNamespace

    from firmware.control import STOP_SPEED_RATIO, _lean
    adm = _adm()
    intent = SimpleNamespace(force_mps2=0.3)
    ax = SimpleNamespace(admittance=adm, intent=intent, rest_force_mps2=0.02)
    assert _lean(ax, 0.2, 0.1, 0.5, 2.0) == pytest.approx((0.3 - 0.1) / G)  # pushed: the payload speed no part
    adm.reset(0.3)
    for _ in range(round(0.3 / DT)):
        adm.step(0.0, 45.0, 1.25, -1.0, 1.0, (0.3, 0.0, 0.0), 0.0)
    assert adm.stopping
    k = STOP_SPEED_RATIO * math.sqrt(G / 2.0)
    assert k > 0.0
    assert _lean(ax, 0.2, -0.1, 0.21, 2.0) == pytest.approx((0.02 + 0.1 + k * 0.01) / G)
    assert _lean(ax, 0.2, -0.1, 0.19, 2.0) == pytest.approx((0.02 + 0.1 - k * 0.01) / G)


@pytest.mark.known_violation("intent", "a Hall noise of 3 times and a vibration of 4 times the"
                                       " datasheet's walk 45 kg on 2.8 m 12-18 mm: README")
@pytest.mark.parametrize("seed", [1, 2])
def test_untouched_with_a_noisy_hall_the_encoder_zero_is_refined_and_it_stays(seed):
    """1 deg of Hall noise and 0.2 deg of 9 Hz vibration (three and four times the datasheet's):
    the homing's 0.5 s average left the encoders' zero 0.5-0.6 mrad off on these seeds, 0.25 N
    on 45 kg, past the deadband with the estimate's noise: with the zero kept from homing
    (zero_track_time_s 0) 132-136 mm in 13 s, still 12 mm/s at the end. The zero follows the
    Hall after homing: 12.2 / -12.6 mm (seeds 1 / 2; seeds 1-6 -12.6 to 16.8 mm, the observer
    on the filter's angle -1.1 to 23.7), below 0.4 mm/s over the last 4 s."""
    scn = common.scenario("coop", 2.8, 14.0, seed, payload={"mass_kg": 45.0}, gantry={"x_m": 0.6}, operator=[],
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}],
                          angle_sensor={"hall_noise_deg": 1.0, "vibration_deg": 0.2})
    tr = common.run(scn, common.config(INTENT))
    x = tr.truth["x_m"]
    assert abs(x[-1] - x[int(1.0 / DT)]) < 0.02
    assert abs(x[-1] - x[-2000]) / 4.0 < 0.001


@pytest.mark.parametrize("observer_angle,observer_input", [("encoder", "command"), ("filtered", "blend"),
                                                           ("filtered", "fused")])
@pytest.mark.parametrize("mass_kg,length_m,observer_hz,seed", [
    (10.0, 2.8, 1.0, 1), (10.0, 2.8, 1.0, 2), (10.0, 1.5, 1.0, 1), (45.0, 2.8, 3.0, 1)])
def test_untouched_the_force_loop_does_not_ring_at_rest(mass_kg, length_m, observer_hz, seed, observer_angle,
                                                        observer_input):
    """Fed the angle filter's output and the commanded acceleration (through a first-order model
    of the drive's lag), the observer, with the lean following its force, rang once it was 2.5
    Hz or more (a light payload's speedup: 3 Hz on 10 kg): untouched, 10 kg on 2.8 m ran the cart
    at 37 mm/s rms, 17 on 1.5 m, 45 kg with a 3 Hz observer 38 (all four cases fail with
    ``observer_angle = "filtered"`` and ``observer_input = "command"``; with the filter also fed
    that commanded input it rang as much, so it is not the two inputs' difference). Fed the
    encoder (shipped), or the filter's output with the fused acceleration at rest (blend) or
    always (fused), it does not (3 / 0.6 mm/s). (The cable's vibration is off here: the loop's
    own ringing.)"""
    scn = common.scenario("coop", length_m, 10.0, seed, payload={"mass_kg": mass_kg}, gantry={"x_m": 0.6},
                          operator=[], pendant_events=[{"at_s": 0.8, "mode": "cooperation"}],
                          angle_sensor={"vibration_deg": 0.0})
    tr = common.run(scn, common.config({"cooperation": {"law": "intent", "observer_hz": observer_hz,
                                                        "observer_angle": observer_angle,
                                                        "observer_input": observer_input}}))
    v = tr.truth["vx_mps"][_after(tr, 4.0)]
    # (it does move: the drive's jitter, the sensors' noise; on the encoder, 2.9-3.0 mm/s on 10 kg at
    # 2.8 m, 96 % of it a 4.5 Hz limit cycle of the encoder's count, the cart 0.15 mm either way:
    # the cable's vibration, larger than half a count, dithers it when on)
    assert 1e-5 < np.std(v) < (0.005 if observer_angle == "encoder" else 0.003)
