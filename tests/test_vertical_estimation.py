"""Payload acceleration, data reconciliation, operator force and mass (eq. 27-33)."""
import random

import numpy as np
import pytest

from firmware.estimation.vertical import (
    FUSION_CONSTRAINT,
    G,
    MassEstimator,
    axial_terms,
    operator_force,
    payload_acceleration,
    reconcile,
)

SIG = (0.3, 0.05, 0.02, 0.3, 0.15)


def test_reconciliation_satisfies_its_constraint_exactly():
    rng = random.Random(5)
    for _ in range(200):
        values = [rng.uniform(-12, 12) for _ in range(5)]
        sigmas = [rng.uniform(0.01, 1.0) for _ in range(5)]
        out = reconcile(values, sigmas, FUSION_CONSTRAINT)
        assert sum(a * x for a, x in zip(FUSION_CONSTRAINT, out)) == pytest.approx(0.0, abs=1e-12)


def test_reconciliation_of_two_equal_variance_terms_is_the_average():
    assert reconcile([1.0, 3.0], [0.5, 0.5], [1.0, -1.0]) == pytest.approx([2.0, 2.0])


def test_reconciliation_moves_the_least_trusted_term_most():
    out = reconcile([0.0, 0.0, -9.81, 0.0, -9.5], SIG, FUSION_CONSTRAINT)
    moves = [abs(o - v) for o, v in zip(out, [0.0, 0.0, -9.81, 0.0, -9.5])]
    assert moves[2] < moves[4] and moves[1] < moves[0]


def test_every_method_gives_minus_g_at_rest():
    terms = axial_terms(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9)
    for method in ("accelerometer", "individual", "fusion"):
        assert payload_acceleration(method, terms, -G, 0.9, 1.35, SIG) == pytest.approx(-G)


def test_centripetal_term_scales_to_the_payload():
    # swinging through vertical at 0.5 rad/s: a(d) = -g - d w^2 ; the accelerometer is at L_a
    terms = axial_terms(0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.9)
    a_la = -G - 0.9 * 0.25
    assert payload_acceleration("individual", terms, a_la, 0.9, 1.35, SIG) == pytest.approx(-G - 1.35 * 0.25)
    assert payload_acceleration("fusion", terms, a_la, 0.9, 1.35, SIG) == pytest.approx(-G - 1.35 * 0.25)
    assert payload_acceleration("accelerometer", terms, a_la, 0.9, 1.35, SIG) == pytest.approx(a_la)


def test_operator_force_sign():
    m = 45.0
    assert operator_force(m * G, m, -G) == pytest.approx(0.0)
    assert operator_force(m * G - 20.0, m, -G) == pytest.approx(20.0)  # lifting lightens the cable


def test_rls_recovers_a_known_mass_from_noisy_data():
    rng = np.random.default_rng(2)
    est = MassEstimator(forgetting=0.998, initial_variance_kg2=1e4)
    true_mass = 31.7
    for k in range(2000):
        a = -G + 0.5 * np.sin(k * 0.01) + rng.normal(0, 0.1)
        tension = true_mass * -(-G + 0.5 * np.sin(k * 0.01)) + rng.normal(0, 2.0)
        est.update(tension, a)
    assert est.mass_kg == pytest.approx(true_mass, abs=0.3)


def test_rls_follows_a_change_of_payload():
    est = MassEstimator(forgetting=0.99, initial_variance_kg2=1e4)
    for _ in range(500):
        est.update(10 * G, -G)
    for _ in range(1000):
        est.update(40 * G, -G)
    assert est.mass_kg == pytest.approx(40.0, abs=0.1)
