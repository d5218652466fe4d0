"""Cable angle: eq. 1 deadband, the Fig. 3 rate limiter, homing, cross-check, Kalman."""
import math
import random

import numpy as np
import pytest

from firmware.estimation.cable_angle import (
    DEG,
    AngleKalman,
    DisagreementMonitor,
    EncoderHoming,
    MagnitudeRateLimiter,
    beta1,
    deadband,
    hall_angle,
)

DB = 1.0


@pytest.mark.parametrize("theta_in,expected", [
    (0.0, 0.0), (0.5, 0.0), (-0.99, 0.0), (1.0, 0.0), (-1.0, 0.0),
    (1.5, 0.5), (-1.5, -0.5), (3.0, 2.0), (-10.0, -9.0),
])
def test_deadband_table(theta_in, expected):
    assert deadband(theta_in, DB) == pytest.approx(expected)


def test_rate_limiter_rises_slowly_and_falls_fast():
    rl = MagnitudeRateLimiter(rise_per_s=10.0, fall_per_s=1000.0)
    dt = 0.002
    # a step to 1.0: rises at 10/s -> 0.02 per cycle
    outs = [rl.step(1.0, dt) for _ in range(5)]
    assert outs == pytest.approx([0.02, 0.04, 0.06, 0.08, 0.10])
    # back to zero: falls at 1000/s -> 2.0 per cycle, so at once
    assert rl.step(0.0, dt) == 0.0
    # negative input: magnitude limited the same, sign put back
    outs = [rl.step(-1.0, dt) for _ in range(3)]
    assert outs == pytest.approx([-0.02, -0.04, -0.06])
    # a fall limited too when the fall rate is small
    rl2 = MagnitudeRateLimiter(rise_per_s=1000.0, fall_per_s=10.0)
    assert rl2.step(1.0, dt) == 1.0
    assert [rl2.step(0.5, dt) for _ in range(2)] == pytest.approx([0.98, 0.96])


def test_rate_limiter_removes_small_fast_oscillation_without_lag_on_the_way_down():
    rl = MagnitudeRateLimiter(rise_per_s=2 * DEG, fall_per_s=300 * DEG)
    dt = 0.002
    t = np.arange(0, 2, dt)
    vib = 0.3 * DEG * np.sin(2 * np.pi * 10 * t)  # small 10 Hz cable vibration
    out = np.array([rl.step(x, dt) for x in vib])
    # |x| falls to zero every half period (50 ms) and the output with it: it never exceeds
    # about rise x 50 ms = 0.1 deg
    assert np.max(np.abs(out[250:])) < 0.4 * np.max(np.abs(vib))
    # a slow decay to zero is followed at once (falling limit far above it)
    rl.reset(2 * DEG)
    slow = 2 * DEG * np.exp(-t / 0.3)
    out = np.array([rl.step(x, dt) for x in slow])
    assert np.max(np.abs(out - slow)) < 0.01 * DEG


def test_beta1():
    assert beta1(0.0, 0.3) == pytest.approx(0.3)
    assert beta1(0.3, 0.0) == 0.0
    t1, t2 = 0.2, 0.1
    e = (math.cos(beta1(t1, t2)) * math.sin(t1), math.sin(beta1(t1, t2)),
         -math.cos(beta1(t1, t2)) * math.cos(t1))
    assert math.hypot(*e) == pytest.approx(1.0)
    assert e[0] / -e[2] == pytest.approx(math.tan(t1)) and e[1] / -e[2] == pytest.approx(math.tan(t2))


def test_hall_calibration():
    assert hall_angle(0.11, 0.01, 2.0) == pytest.approx(0.05)


def test_homing_zeroes_the_encoder_from_the_hall_average():
    rng = random.Random(3)
    h = EncoderHoming(cycles=250, max_motion_rad=2 * DEG)
    true_angle, enc_zero = 0.4 * DEG, -7.3 * DEG
    while not h.done:
        h.add(true_angle - enc_zero, true_angle + rng.gauss(0, 0.3 * DEG))
    assert abs((true_angle - enc_zero) + h.zero_rad - true_angle) < 0.1 * DEG


def test_homing_restarts_when_the_cable_moves():
    h = EncoderHoming(cycles=10, max_motion_rad=1 * DEG)
    for _ in range(9):
        h.add(0.0, 0.0)
    h.add(3 * DEG, 3 * DEG)  # moved: the average starts again from the next sample
    assert not h.done
    for _ in range(9):
        h.add(3 * DEG, 3 * DEG)
    assert not h.done
    h.add(3 * DEG, 3 * DEG)
    assert h.done


def test_disagreement_monitor_needs_persistence():
    m = DisagreementMonitor(limit=1.0, cycles=3)
    assert [m.step(0, d) for d in (2, 2, 0, 2, 2, 2)] == [False, False, False, False, False, True]


def _pendulum(length, seconds, dt, amp):
    w = math.sqrt(9.81 / length)
    t = np.arange(0, seconds, dt)
    return t, amp * np.cos(w * t), -amp * w * np.sin(w * t)


@pytest.mark.parametrize("model", ["pendulum", "kinematic3"])
def test_kalman_follows_a_pendulum_far_better_than_the_hall(model):
    rng = np.random.default_rng(11)
    dt, length, hall_sigma = 0.002, 1.25, 0.3 * DEG
    t, theta, theta_dot = _pendulum(length, 10.0, dt, 3 * DEG)
    count = 2 * math.pi / 4000
    kf = AngleKalman(model, dt, 0.026 * DEG, hall_sigma, 1.0, 0.5, length)
    kf.initialise(theta[0])
    est, est_rate, hall_err = [], [], []
    for k in range(len(t)):
        enc = round(theta[k] / count) * count
        hall = theta[k] + rng.normal(0, hall_sigma)
        kf.step(enc, hall, 0.0, length)
        est.append(kf.angle_rad)
        est_rate.append(kf.rate_radps)
        hall_err.append(hall - theta[k])
    err = np.array(est)[500:] - theta[500:]
    rms, hall_rms = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(np.array(hall_err) ** 2))
    assert rms < 0.2 * hall_rms
    assert rms < 0.05 * DEG
    rate_err = np.array(est_rate)[500:] - theta_dot[500:]
    assert np.sqrt(np.mean(rate_err ** 2)) < 1.5 * DEG  # 1.5 deg/s of a 8.4 deg/s swing


def test_kalman_runs_on_prediction_when_a_frame_is_missing():
    kf = AngleKalman("pendulum", 0.002, 0.026 * DEG, 0.3 * DEG, 1.0, 20.0, 1.25)
    kf.initialise(2 * DEG)
    kf.step(None, None, 0.0, 1.25)
    assert kf.angle_rad == pytest.approx(2 * DEG, rel=1e-3)


def test_the_scalar_pendulum_filter_is_filterpys_to_rounding():
    """The cycle's fast path against the reference: the same inputs, cable lengths that
    change, periods without a measurement; states, covariances and NIS agree to 1e-9."""
    from firmware.estimation.cable_angle import PendulumKalman

    rng = random.Random(7)
    ref = AngleKalman("pendulum", 0.002, 0.026 * DEG, 0.3 * DEG, 1.0, 0.5, 1.25)
    fast = PendulumKalman(0.002, 0.026 * DEG, 0.3 * DEG, 1.0, 1.25)
    ref.initialise(0.01)
    fast.initialise(0.01)
    length = 1.35
    for k in range(20_000):
        if k % 700 == 0:
            length = rng.uniform(0.8, 2.8)
        u = rng.gauss(0.0, 0.5)
        theta = 0.05 * math.sin(0.01 * k)
        if rng.random() < 0.1:
            enc = hall = None
        else:
            enc, hall = theta + rng.gauss(0, 5e-4), theta + rng.gauss(0, 5e-3)
        ref.step(enc, hall, u, length)
        fast.step(enc, hall, u, length)
        assert fast.angle_rad == pytest.approx(ref.angle_rad, rel=1e-9, abs=1e-15)
        assert fast.rate_radps == pytest.approx(ref.rate_radps, rel=1e-9, abs=1e-13)
        assert fast.nis == pytest.approx(ref.nis, rel=1e-7, abs=1e-12)
    P = np.array([[fast.p00, fast.p01], [fast.p10, fast.p11]])
    assert np.allclose(P, ref.kf.P, rtol=1e-9, atol=0)


def test_the_encoder_zero_follows_the_hall_after_homing():
    """Homing averages 0.5 s of a noisy Hall: its error (0.3 mrad on the datasheet's 0.3 deg of
    noise, 1.1 mrad on 1 deg) stayed in the fused angle all run, a force m g times it that
    cooperation followed. After homing the zero follows the Hall (a first-order low-pass, each
    sample clipped to the disagreement limit so a noisy Hall pulls it both ways alike)."""
    true_zero, sigma, alpha = 0.0123, 1.0 * DEG, 0.002 / 10.0
    homed, tracked = [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        h = EncoderHoming(cycles=250, max_motion_rad=2 * DEG)
        while not h.done:
            h.add(0.0, true_zero + rng.normal(0.0, sigma))
        homed.append(h.zero_rad - true_zero)
        fixed = EncoderHoming(cycles=1, max_motion_rad=2 * DEG)
        fixed.add(0.0, h.zero_rad)
        for _ in range(round(30.0 / 0.002)):
            hall = true_zero + rng.normal(0.0, sigma)
            h.track(0.0, hall, alpha, 2 * DEG)
            fixed.track(0.0, hall, 0.0, 2 * DEG)  # (alpha 0: as homed)
        assert fixed.zero_rad - true_zero == homed[-1]
        tracked.append(h.zero_rad - true_zero)
    rms = lambda e: math.sqrt(sum(x * x for x in e) / len(e))  # noqa: E731
    assert 0.7e-3 < rms(homed) < 1.6e-3                 # sigma / sqrt(250)
    assert rms(tracked) < 0.3 * rms(homed)               # sigma sqrt(alpha / 2): 0.18 mrad
    # one sample of a fault-sized disagreement moves it by alpha times the limit at most
    z = h.zero_rad
    h.track(0.0, z + 30 * DEG, alpha, 2 * DEG)
    assert h.zero_rad - z == pytest.approx(alpha * 2 * DEG)
