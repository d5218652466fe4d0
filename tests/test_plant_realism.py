"""The simulated plant's imperfections against what the parts would do: drive feedback
in encoder counts with one period of delay and velocity from position differences,
Coulomb friction with breakaway on the carts, the winch's drum inertia, the ADXL330's
gain, cross-axis sensitivity, warm-up drift and output filter, the cable's vibration."""
import math
import random

import numpy as np
import pytest

from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION as CW
from firmware.drive_feedback import DriveFeedback
from firmware.units import DEG, G
from hil_sim import scenario
from hil_sim.drives import Feedback, VelocityLoop
from hil_sim.plant import Plant
from hil_sim.sensors import Sensors
from hil_sim.sim import Simulator

DT = 0.001
QUIET_ACCEL = {"noise_xy_ug_per_rthz": 0.0, "noise_z_ug_per_rthz": 0.0, "bias_walk_mps2_per_rts": 0.0,
               "bias_mps2": 0.0}


def _enabled(sim, axis):
    d = sim.drives[axis]
    d.state = d.state.OPERATION_ENABLED
    d.watchdog_cycles = 10 ** 9
    return d


def _status(sim, frames, name):
    spec = sim.codec.specs[name]
    for msg in frames:
        if msg.arbitration_id == spec.frame_id:
            return sim.codec.decode(spec, msg.data)[0]
    raise AssertionError(f"no {name}")


# -- drive feedback ------------------------------------------------------------------------
def test_feedback_counts_and_one_period_of_delay():
    fb = Feedback(1e-5, PERIOD_S, 0.0)
    rng = random.Random(3)
    xs, reported = [], []
    x = 0.0
    for _ in range(400):
        x += rng.uniform(0.0, 4e-4)
        xs.append(x)
        reported.append(fb.sample(x))
    pos = np.array([p for p, _ in reported])
    counts = pos / 1e-5
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6          # whole counts
    late = pos[1:] - np.array(xs[:-1])                               # against the period before
    assert np.max(np.abs(late)) <= 0.5e-5 + 1e-12
    assert np.max(np.abs(late)) > 0.4e-5                             # and it does quantise
    now = pos[1:] - np.array(xs[1:])                                 # against this period's
    assert np.mean(now) == pytest.approx(-np.mean(np.diff(xs)), abs=1e-5)  # a period's travel behind


def test_the_velocity_is_the_difference_of_the_drives_counts():
    """The drive's TPDO1 carries its position in counts; the firmware differences the
    velocity from consecutive positions (firmware/drive_feedback.py): one count a period
    is 5 mm/s at 10 um and 2 ms, so 0.123 m/s reads as 0.12 or 0.125, never the true one."""
    sim = Simulator(scenario.from_dict({}))
    d = _enabled(sim, "X")
    d.command(CW, 0.123)
    fb = DriveFeedback(1 / sim.count_m["X"])
    rows = []
    for k in range(600):
        st = fb.step(_status(sim, sim.period(), "DRIVE_X_STATUS"), True, k)
        rows.append((st.position_m, st.velocity_mps, sim.plant.s.vcx))
    pos, vel, true = (np.array(c) for c in zip(*rows))
    steady = slice(300, None)
    diff = np.diff(pos) / PERIOD_S
    np.testing.assert_allclose(vel[1:][steady], diff[steady], atol=1e-9)
    values = set(np.round(vel[steady], 6))
    assert values <= {0.12, 0.125}                                   # one count a period: 5 mm/s
    assert len(values) == 2
    assert np.mean(vel[steady]) == pytest.approx(0.123, abs=1e-3)
    assert 1e-3 < np.std(vel[steady] - true[steady]) < 4e-3          # not the true velocity


def test_winch_drive_counts_its_motor_encoder():
    count_m = 0.2 / 4000
    sim = Simulator(scenario.from_dict({"drives": {"winch_count_m": count_m}}))
    d = _enabled(sim, "Z")
    d.command(CW, 0.1)
    counts, truth = [], []
    for _ in range(300):
        counts.append(_status(sim, sim.period(), "DRIVE_Z_STATUS").position_actual)
        truth.append(sim.plant.s.length_m - sim.sc.payload.cm_offset_m)
    assert all(isinstance(c, int) for c in counts)
    # whole counts of 50 um, a period behind the cable (the latch, then the TPDO)
    err = np.array(counts[1:]) * count_m - np.array(truth[:-1])
    assert np.max(np.abs(err)) <= 0.5 * count_m + 1e-9 and np.max(np.abs(err)) > 0.1 * count_m
    assert 0.02 < (counts[-1] - counts[0]) * count_m < 0.06


# -- friction ------------------------------------------------------------------------------
def _cart(coulomb=40.0, rolling=0.005, ratio=1.5, mass=0.1):
    return Plant.hanging(mass, 1.25, 1.0, 1.0, cart_mass_x_kg=350.0, cart_mass_y_kg=170.0,
                         friction_x_Nspm=30.0, friction_y_Nspm=20.0, coulomb_x_N=coulomb,
                         coulomb_y_N=25.0, rolling_coefficient=rolling, breakaway_ratio=ratio)


def test_a_cart_breaks_away_only_beyond_its_static_friction():
    p = _cart()
    fc = 40.0 + 0.005 * 350.1 * G
    assert p.kinetic_friction_N(0) == pytest.approx(fc)
    ramp = 200.0  # N/s
    t, moved_at = 0.0, None
    while t < 2.0:
        f = ramp * t
        p.step(DT, f, 0.0, 0.0, (0.0, 0.0, 0.0))
        t += DT
        if moved_at is None and p.s.vcx != 0.0:
            moved_at = f
        if moved_at is None:
            assert p.s.cx == 1.0  # stuck: not a micron of creep
    assert moved_at == pytest.approx(1.5 * fc, abs=ramp * DT * 1.5)
    # sliding: the acceleration is the force beyond the kinetic friction
    p2 = _cart()
    for _ in range(200):
        p2.step(DT, 300.0, 0.0, 0.0, (0.0, 0.0, 0.0))
    expected = (300.0 - fc - 30.0 * p2.s.vcx) / 350.0
    assert p2.acc.acx == pytest.approx(expected, rel=0.03)


def test_a_sliding_cart_sticks_when_the_force_drops():
    p = _cart()
    for _ in range(300):
        p.step(DT, 300.0, 0.0, 0.0, (0.0, 0.0, 0.0))
    assert p.s.vcx > 0.05 and not p.stuck[0]
    v, stopped = p.s.vcx, None
    for k in range(3000):
        p.step(DT, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0))  # let go: friction stops it
        if stopped is None and p.stuck[0]:
            stopped = (k + 1) * DT
    fc = p.kinetic_friction_N(0)
    assert p.stuck[0] and p.s.vcx == 0.0
    assert stopped == pytest.approx(350.0 * v / fc, rel=0.1)  # mostly the Coulomb friction's doing
    x = p.s.cx
    for _ in range(500):
        p.step(DT, 1.3 * fc, 0.0, 0.0, (0.0, 0.0, 0.0))  # beyond the kinetic, below the static
    assert p.s.cx == x and p.stuck[0]


def test_the_velocity_loop_winds_up_past_the_breakaway():
    """A slow command on a stuck cart: nothing moves until the loop's integral has built up
    the breakaway force, then the cart follows."""
    sim = Simulator(scenario.from_dict({"payload": {"mass_kg": 45.0}}))
    d = _enabled(sim, "X")
    d.command(CW, 0.002)
    fs = 1.5 * sim.plant.kinetic_friction_N(0)
    x0, forces, first = sim.plant.s.cx, [], None
    for k in range(500):
        sim.advance()
        loop = sim.loops["X"]
        forces.append(loop.integral + loop.kp * (d.velocity_reference - sim.plant.s.vcx))
        if first is None and sim.plant.s.cx != x0:
            first = k
    assert first is not None and first > 2  # it sat still for some periods
    assert 0.6 * fs < max(forces[:first]) < 1.2 * fs
    assert sim.plant.s.vcx == pytest.approx(0.002, abs=1e-3)


# -- winch ---------------------------------------------------------------------------------
def test_the_winch_sags_under_a_load_step_and_recovers():
    sc = scenario.from_dict({"faults": [{"kind": "overload", "source": "Z", "start_s": 0.2,
                                         "extra_mass_kg": 20.0}]})
    sim = Simulator(sc)
    _enabled(sim, "Z")
    sim.drives["Z"].command(CW, 0.0)
    rates, lengths = [], []
    for _ in range(500):
        sim.advance()
        rates.append(sim.plant.s.length_rate_mps)
        lengths.append(sim.plant.s.length_m)
    rates = np.array(rates)
    assert np.max(np.abs(rates[:90])) < 1e-4   # holds its load from the start
    assert 2e-3 < np.max(rates[100:]) < 0.05   # the extra 196 N pays cable out briefly
    assert abs(rates[-1]) < 1e-3               # the integral takes the new load
    sag = lengths[-1] - lengths[0]
    assert 3e-4 < sag < 1.5e-3  # 0.76 mm: the extra 196 N until the velocity loop's integral takes it


def test_the_winch_follows_through_its_inertia():
    """A step of 0.2 m/s (ramped at 3 m/s^2): the rate lags the reference, then settles on it."""
    sim = Simulator(scenario.from_dict({}))
    _enabled(sim, "Z")
    sim.drives["Z"].command(CW, 0.2)
    refs, rates = [], []
    for _ in range(250):
        sim.advance()
        refs.append(sim.drives["Z"].velocity_reference)
        rates.append(sim.plant.s.length_rate_mps)
    refs, rates = np.array(refs), np.array(rates)
    ramp = refs < 0.2
    assert 1e-3 < np.max(refs[ramp] - rates[ramp]) < 0.05  # behind on the ramp
    assert rates[-1] == pytest.approx(0.2, abs=2e-3)


def test_the_loop_holds_its_force_limit():
    loop = VelocityLoop(395.0, 15.0, 2500.0)
    assert loop.force(10.0, 0.0, DT) == 2500.0
    assert loop.integral == 0.0  # no wind-up while saturated


# -- accelerometer -------------------------------------------------------------------------
def _at_rest_means(accel):
    sim = Simulator(scenario.from_dict({"accelerometer": accel, "angle_sensor": {"vibration_deg": 0.0}}))
    spec = sim.codec.specs["ACCELEROMETER"]
    xs, ys, zs = [], [], []
    for _ in range(500):
        for msg in sim.period():
            if msg.arbitration_id == spec.frame_id:
                a = sim.codec.decode(spec, msg.data)[0]
                xs.append(a.accel_x_mps2)
                ys.append(a.accel_y_mps2)
                zs.append(a.accel_z_mps2)
    return np.mean(xs), np.mean(ys), np.mean(zs)


def test_accelerometer_gain_and_cross_axis_at_rest():
    """At rest the cable's specific force is g along it: Z reads -g gain_z, X and Y read
    their shares of it, -g gain cross."""
    x, y, z = _at_rest_means({**QUIET_ACCEL, "warmup_K": 0.0})
    assert z == pytest.approx(-G * 1.02, abs=0.005)
    assert x == pytest.approx(-G * 1.03 * -0.006, abs=0.004)
    assert y == pytest.approx(-G * 0.975 * 0.01, abs=0.004)
    ideal = {**QUIET_ACCEL, "warmup_K": 0.0, "gain_z": 1.0, "cross_xz": 0.0, "cross_yz": 0.0}
    x, y, z = _at_rest_means(ideal)
    assert z == pytest.approx(-G, abs=0.005) and abs(x) < 0.004 and abs(y) < 0.004


def test_a_drawn_part_is_within_the_datasheet_and_repeatable():
    a = scenario.from_dict({"accelerometer": {"draw_part": True}})
    b = scenario.from_dict({"accelerometer": {"draw_part": True}, "run": {"seed": 2}})
    ma = Simulator(a).sensors.accel_matrix
    mb = Simulator(b).sensors.accel_matrix
    assert ma == Simulator(a).sensors.accel_matrix and ma != mb
    for m in (ma, mb):
        for i in range(3):
            assert 0.9 <= m[i][i] <= 1.1
            for j in range(3):
                if i != j:
                    assert abs(m[i][j] / m[i][i]) <= 0.02


def test_accelerometer_output_filter_step():
    """A step of the cart's acceleration (the payload not yet moving) seen through the
    first-order output filter at 50 Hz: exp(-2 pi 50 t)."""
    sc = scenario.from_dict({"accelerometer": {**QUIET_ACCEL, "warmup_K": 0.0, "cross_xz": 0.0,
                                               "cross_xy": 0.0}})
    p = Plant.hanging(45.0, 1.35, 1.0, 1.0, cart_mass_x_kg=350.0, cart_mass_y_kg=170.0,
                      friction_x_Nspm=0.0, friction_y_Nspm=0.0)
    p.acc.tension_N = 45.0 * G
    sen = Sensors(sc, p, PERIOD_S, random.Random(1))
    assert abs(sen.accelerometer().accel_x_mps2) < 1e-9
    p.acc.acx = 3.0
    final = 1.03 * 3.0 * (1 - 0.9 / 1.35)  # x's gain, q_x = a_c (1 - d / l) at that instant
    xs = np.array([sen.accelerometer().accel_x_mps2 for _ in range(20)])
    k = np.arange(1, 21)
    expected = final * (1 - np.exp(-2 * math.pi * 50.0 * PERIOD_S * k))
    np.testing.assert_allclose(xs, expected, rtol=1e-6, atol=1e-9)
    assert 0.4 * final < xs[0] < 0.55 * final  # one period is 0.63 of the 3.2 ms time constant


def test_accelerometer_warms_up():
    sc = scenario.from_dict({"accelerometer": {**QUIET_ACCEL, "warmup_K": 4.0, "warmup_time_s": 300.0}})
    sen = Simulator(sc).sensors
    z0 = sen.accelerometer(0.0, 0.0).accel_z_mps2
    sen._accel_out = None  # the filter's state aside: the offset alone
    z1 = sen.accelerometer(0.0, 600.0).accel_z_mps2
    drift = 4.0 * (1 - math.exp(-2.0)) * -1.0e-3 * 9.80665
    assert z1 - z0 == pytest.approx(drift, rel=1e-3)
    assert -0.05 < z1 - z0 < -0.02


def test_load_cell_filter_step():
    """The load cell amplifier's first-order low-pass (off by default): a tension step
    reaches 1 - exp(-2 pi f t)."""
    sc = scenario.from_dict({"load_cell": {"noise_N": 0.0, "filter_hz": 20.0}})
    p = Plant.hanging(45.0, 1.35, 1.0, 1.0, cart_mass_x_kg=350.0, cart_mass_y_kg=170.0,
                      friction_x_Nspm=0.0, friction_y_Nspm=0.0)
    p.acc.tension_N = 400.0
    sen = Sensors(sc, p, PERIOD_S, random.Random(1))
    assert sen.load_cell().tension_N == 400.0
    p.acc.tension_N = 500.0
    ts = np.array([sen.load_cell().tension_N for _ in range(30)])
    expected = 400.0 + 100.0 * (1 - np.exp(-2 * math.pi * 20.0 * PERIOD_S * np.arange(1, 31)))
    np.testing.assert_allclose(ts, expected, rtol=1e-9)
    off = Sensors(scenario.from_dict({"load_cell": {"noise_N": 0.0}}), p, PERIOD_S, random.Random(1))
    assert off.load_cell().tension_N == 500.0


# -- cable vibration -----------------------------------------------------------------------
@pytest.mark.parametrize("name, lo, hi", [(None, 2.7, 2.9), ("vibration_rate", 11.0, 11.4)])
def test_cable_vibration_rate(name, lo, hi):
    """0.05 deg at 9 Hz (shipped): 2.8 deg/s peak; 0.2 deg at 9 Hz: 11.3 deg/s, beyond the
    firmware's 8 deg/s rising rate limit of |theta_p1|."""
    from pathlib import Path
    sc = scenario.from_dict({}) if name is None else \
        scenario.load(Path(__file__).parent / "data" / "scenarios" / f"{name}.toml")
    sim = Simulator(sc)
    vib = []
    for _ in range(500):
        sim.period()
        vib.append(sim.sensors.vibration_rad)
    rate = np.max(np.abs(np.diff(vib))) / PERIOD_S / DEG
    assert lo < rate < hi


def _bridge_at_speed():
    """A simulator with the bridge's drive enabled and run up to 0.2 m/s (and its drive)."""
    sim = Simulator(scenario.from_dict({}))
    d = _enabled(sim, "X")
    d.command(CW, 0.2)
    for _ in range(400):
        sim.period()
    return sim, d


@pytest.mark.parametrize("every", [1, 2, 3])
def test_the_velocity_is_over_the_drives_clock_whenever_the_sync_comes(every):
    """In real time the firmware's SYNCs come late, or skip periods: the drive latches its
    position on its own servo clock and the firmware differences over the periods that
    really passed, so the velocity is right still (taken over the time between SYNCs as
    if one period, it was doubled, or zero, after a late one)."""
    sim, d = _bridge_at_speed()
    fb, cycle = DriveFeedback(1 / sim.count_m["X"]), 0
    reported = []
    for _ in range(60):
        for _ in range(every):
            sim.advance()
            cycle += 1
        reported.append(fb.step(_status(sim, sim.answer_sync(), "DRIVE_X_STATUS"), True, cycle).velocity_mps)
    reported = reported[1:]  # the first has nothing to difference against
    assert np.mean(reported) == pytest.approx(0.2, abs=0.004)
    assert max(reported) < 0.2 + 0.006 and min(reported) > 0.2 - 0.006  # one count a period at most


def test_a_drive_interpolates_its_setpoint_so_the_sampled_acceleration_is_the_periods():
    """Cyclic synchronous velocity: the drive ramps its setpoint over the SYNC period. The
    payload's acceleration (hence the tension a load cell samples) at the end of a period is
    then the period's mean acceleration, not a phase of a staircase's ripple (with the
    reference stepped once a period it read 6.5 % low during a 0.6 Hz move)."""
    sim = Simulator(scenario.from_dict({}))
    _enabled(sim, "Z")
    rates, accels = [], []
    for k in range(1500):
        t = k * PERIOD_S
        sim.drives["Z"].command(CW, 0.45 * math.sin(2 * math.pi * 0.625 * t))
        sim.advance()
        rates.append(sim.plant.s.length_rate_mps)
        accels.append(sim.plant.length_accel)
    rates, accels = np.array(rates), np.array(accels)
    mean_accel = np.diff(rates) / PERIOD_S
    sampled = accels[1:]
    gain = float(np.dot(sampled, mean_accel) / np.dot(mean_accel, mean_accel))
    assert gain == pytest.approx(1.0, abs=0.01)
    assert np.sqrt(np.mean((sampled - mean_accel) ** 2)) < 0.02 * np.sqrt(np.mean(mean_accel ** 2))


def test_syncs_answered_in_a_burst_still_sample_on_the_sync_grid():
    """In real time this process's physics falls behind at times and then answers SYNCs
    back to back: the drives sample on the SYNCs' grid (their counter), carried there with
    the axis's speed, so the firmware's differenced velocity stays the axis's (sampled at
    the physics' last period, a burst read as zero, then twice the speed)."""
    sim, d = _bridge_at_speed()
    fb, cycle, counter, reported = DriveFeedback(1 / sim.count_m["X"]), 0, 1, []
    plan = [1, 1, 0, 2, 1, 0, 0, 3, 1, 1] * 4  # physics periods run before each SYNC is answered
    for ticks in plan:
        for _ in range(ticks):
            sim.advance()
        frame = _status(sim, sim.answer_sync(counter), "DRIVE_X_STATUS")
        reported.append(fb.step(frame, True, cycle).velocity_mps)
        cycle, counter = cycle + 1, counter % 240 + 1
    steady = reported[2:]
    assert np.mean(steady) == pytest.approx(0.2, abs=0.003)
    assert max(steady) < 0.2 + 0.006 and min(steady) > 0.2 - 0.006


@pytest.mark.parametrize("skip", [2, 5, 30])
def test_after_syncs_the_master_skipped_the_drive_reports_the_latch_of_one_period_ago(skip):
    """A stall of the firmware: no SYNC for ``skip`` periods, then one whose counter says
    so. The drive latched on its own clock meanwhile, so its TPDO1 carries the position of
    one period ago, and the velocity differenced over the periods that passed is the
    axis's at once (latched on SYNC alone, the first TPDO1 after a 30-period stall carried
    the position from before it: 1 mm, then 29 mm in one period, 14 m/s)."""
    sim, d = _bridge_at_speed()
    fb, period, counter, reported = DriveFeedback(1 / sim.count_m["X"]), 0, 1, []
    for k in range(12):
        gap = skip if k in (4, 8) else 1
        for _ in range(gap):
            sim.advance()
        period, counter = period + gap, (counter + gap - 1) % 240 + 1
        frame = _status(sim, sim.answer_sync(counter), "DRIVE_X_STATUS")
        reported.append(fb.step(frame, True, period).velocity_mps)
        d.command(CW, 0.2)  # (the firmware's command after each step: the watchdog stays fed)
    steady = reported[2:]
    assert max(steady) < 0.2 + 0.006 and min(steady) > 0.2 - 0.006, reported
