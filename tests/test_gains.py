"""Closed-loop poles of the linear model are where the formulas place them."""
import numpy as np
import pytest

from firmware.control.gains import (
    G,
    autonomous_gains,
    baseline_gain,
    closed_loop_poles,
    cooperation_gains,
    pendulum_omega,
)

LENGTHS = np.linspace(0.5, 3.0, 11)


def _sorted(z):
    return sorted(np.round(z, 9), key=lambda c: (c.real, c.imag))


def _expected(zeta, w, real_poles):
    disc = np.sqrt(complex(zeta * zeta - 1))
    return [*real_poles, -zeta * w + w * disc, -zeta * w - w * disc]


@pytest.mark.parametrize("length", LENGTHS)
def test_cooperation_poles(length):
    zeta, ratio = 0.9, 1.5
    w = ratio * pendulum_omega(length)
    g = cooperation_gains(length, zeta, ratio)
    p1 = 2 * G * zeta * w / (w * w * length - G)
    poles = closed_loop_poles(g, length)
    # the cart position is not controlled in cooperation: one pole at the origin
    want = _expected(zeta, w, [0.0, -p1])
    assert np.allclose(_sorted(poles), _sorted(want), atol=1e-6)


@pytest.mark.parametrize("length", LENGTHS)
def test_cooperation_poles_with_angle_rate_gain(length):
    zeta, ratio = 0.9, 1.5
    w = ratio * pendulum_omega(length)
    poles = closed_loop_poles(cooperation_gains(length, zeta, ratio, use_angle_rate=True), length)
    assert np.allclose(_sorted(poles), _sorted(_expected(zeta, w, [0.0, -w])), atol=1e-6)


@pytest.mark.parametrize("length", LENGTHS)
def test_autonomous_poles(length):
    zeta, ratio = 0.9, 1.2
    w = ratio * pendulum_omega(length)
    poles = closed_loop_poles(autonomous_gains(length, zeta, ratio), length)
    assert np.allclose(_sorted(poles), _sorted(_expected(zeta, w, [-w, -w])), atol=1e-4)


@pytest.mark.parametrize("length", LENGTHS)
@pytest.mark.parametrize("zeta", np.linspace(0.3, 1.0, 8))
def test_stable_for_every_length_and_damping(length, zeta):
    for ratio in (1.1, 1.5, 3.0):
        coop = closed_loop_poles(cooperation_gains(length, zeta, ratio), length)
        assert np.sum(np.abs(coop) < 1e-9) == 1  # the free cart position
        assert all(p.real < 0 for p in coop if abs(p) > 1e-9)
        auto = closed_loop_poles(autonomous_gains(length, zeta, ratio), length)
        assert all(p.real < 0 for p in auto)


def test_gains_adapt_to_the_length():
    short, long_ = cooperation_gains(1.2, 0.9, 1.5), cooperation_gains(2.5, 0.9, 1.5)
    assert short.k_x == long_.k_x == 0 and short.k_theta_p == long_.k_theta_p == 0
    assert short.k_v != pytest.approx(long_.k_v)


def test_baseline_is_tuned_for_one_length():
    k = baseline_gain(2.5, 0.7)
    # velocity proportional to angle: damping K / (2 sqrt(g L))
    assert k / (2 * np.sqrt(G * 2.5)) == pytest.approx(0.7)
    assert k / (2 * np.sqrt(G * 1.2)) > 0.9  # the same gain at 1.2 m is another controller
