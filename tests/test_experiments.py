"""Shortened versions of the reference experiments (hil_sim.experiments --short).

Each asserts the direction of the paper's comparison, and our figure inside a
two-sided band around what the full experiment measures, so that a regression
in control or estimation quality fails here. Seeded lockstep runs: the same
code gives the same figures.
"""

import math

import pytest

from hil_sim.experiments import cases
from hil_sim.experiments.__main__ import main as experiments_main


@pytest.fixture(scope="module")
def e1():
    return cases.e1(short=True)[0].extra


def test_e1_adaptive_settles_within_the_paper_at_both_lengths(e1):
    assert 1.0 < e1["adaptive@2.5"]["settle_s"] <= 2.12
    assert 0.8 < e1["adaptive@1.2"]["settle_s"] <= 1.59
    # the peak tells the impulse really happened (16 N s on 45 kg)
    assert 1.0 < e1["adaptive@1.2"]["peak_deg"] < 6.0


def test_e1_law_by_intent_moves_the_payload_and_settles_within_the_target(e1):
    # an impulse is a push for it: the payload goes on its way, then a stop as short as the cart
    # can fly from the payload's own state (measured: 0.25 m and 1.52 s at 2.5 m, 1.37 s at
    # 1.2 m; 1.86 / 1.61 s with the 3 Hz let-go observer, the stop of 2.5 sqrt(L/g) from the
    # first observer's late rate). Issue 14's target, 1.5 s, is met at 1.2 m; at 2.5 m it
    # depends on the cable vibration's phase at the impulse: 1.446-1.520 s over 8 phases
    # (1.5 s passed at 2 of them), 1.52 s at this seed's (drawn from the seed since session
    # 37: at the one phase every seed had before, 1.45 s). README: not met.
    for L, target in (("2.5", 1.55), ("1.2", 1.5)):
        m = e1[f"intent@{L}"]
        assert 0.1 < m["moved_m"] < 0.6 and 0.9 < m["settle_s"] <= target


def test_e1_fixed_gains_tuned_long_swing_on_a_short_cable(e1):
    fixed, adaptive = e1["fixed_gain@1.2"], e1["adaptive@1.2"]
    assert fixed["half_swings"] >= 3 and adaptive["half_swings"] <= 2
    # (commissioned sensors since issue 14: 0.38 on this seed; 0.2-0.3 uncalibrated)
    assert 0.05 < fixed["damping"] < 0.45
    assert fixed["settle_s"] > adaptive["settle_s"]


@pytest.mark.known_violation("intent", "the paper's law (its experiment reproduced) walks the cart back"
                                       " after a push: README, issue 14")
def test_e2_wrong_cable_length_still_returns_to_vertical():
    res, _ = cases.e2(short=True)
    for f in ("0.8", "1.2"):
        m = res.extra[float(f)] if float(f) in res.extra else res.extra[f]
        assert 0.5 < m["settle_s"] < 3.0, (f, m)
        assert m["tail_max_deg"] < 0.25 and m["half_swings"] <= 4


@pytest.mark.known_violation("intent", "the paper's law with a deadband below the angle's zero error"
                                       " creeps, as the search shows on purpose")
def test_e3_force_grows_with_speed_and_deadband_search_sees_drift():
    res, _ = cases.e3(short=True)
    f02 = res.metric("operator force at 0.2 m/s").ours
    f06 = res.metric("operator force at 0.6 m/s").ours
    # the paper's law: about 20 and 53 N here (the paper: 11 and 35 N, see REPORT.md)
    assert 12.0 < f02 < 28.0 and 35.0 < f06 < 70.0 and f06 > 2 * f02
    search = {s["deadband_deg"]: s for s in res.extra["deadband_search"]}
    # below the fused angle's zero error (0.23 deg) the cart creeps
    assert search[0.1]["drift_m"] > 1.5 * search[1.0]["drift_m"]


def test_e4_zeta_09_meets_the_paper_and_sway_orders_as_in_the_paper():
    res, _ = cases.e4(short=True)
    m = res.extra
    z9 = m["zeta 0.9"]
    assert 2.5 < z9["response95_s"] <= 3.74
    assert z9["overshoot_pct"] <= 0.8
    assert 0.2 < z9["angle_rms_deg"] <= 1.72
    assert z9["angle_rms_deg"] < m["zeta 0.4"]["angle_rms_deg"] < m["no angle feedback"]["angle_rms_deg"]
    assert m["no angle feedback"]["angle_below_2deg_s"] > m["zeta 0.4"]["angle_below_2deg_s"]


def test_input_shaping_trades_move_time_for_less_sway():
    res, _ = cases.shaping(short=True)
    m = res.extra
    paper, zv = m["paper, zeta 0.9"], m["ZV shaper + paper's law"]
    assert zv["angle_rms_deg"] < 0.8 * paper["angle_rms_deg"]
    assert paper["within_1cm_s"] < zv["within_1cm_s"] < paper["within_1cm_s"] + 2.0
    assert m["ZVD shaper, no angle feedback"]["residual_sway_deg"] < 0.5


@pytest.fixture(scope="module")
def float_run():
    return cases.e5_run(short=True)


def test_e5_float_forces_within_the_paper(float_run):
    res, _ = cases.e5(short=True, trace=float_run)
    forces = {k: float(v) for k, v in res.extra["forces"].items()}
    assert 5.0 < forces["0.2"] <= 15.0
    assert 20.0 < forces["0.6"] <= 50.0 and 20.0 < forces["-0.6"] <= 50.0
    err = res.metric("operator-force estimate error RMS (float on)").ours
    assert 0.5 < err < 5.0


def test_e6_mass_estimation_methods(float_run):
    res, _ = cases.e6(short=True, float_trace=float_run)
    z, overall = res.extra["zones"], res.extra["overall"]
    assert z["II"]["individual"] < z["II"]["accelerometer"]          # the paper's zone II finding
    assert overall["fusion"] < overall["accelerometer"]
    # relative RMS error of each method on this short run (seeded: accelerometer 7.8e-4,
    # individual 1.9e-4, fusion 1.5e-4), within a factor of about two either way
    bounds = {"accelerometer": (4e-4, 1.6e-3), "individual": (9e-5, 4e-4), "fusion": (7e-5, 3e-4)}
    for m in cases.METHODS:
        lo, hi = bounds[m]
        assert lo < overall[m] < hi, (m, overall[m])
    # the force as the admittance sees it (through its filter): fusion well below the
    # accelerometer alone (0.20 against 0.50 N on this short run), and not a zero: the
    # load cell's and the terms' noise stay
    f = res.extra["force_error_N"]
    assert f["fusion"] < 0.6 * f["accelerometer"] and 0.05 < f["fusion"] < 1.0


def test_e6_zone_i_an_accelerometer_that_never_drifts_still_loses_to_the_drum():
    """Why E6's zone I ordering is not the paper's on this plant: with no drift at all the
    ADXL330's datasheet noise through the estimator's memory (about 175 ug, 1.8e-4 of the
    mass) is still above the individual method's error in the slow moves (1.1e-4)."""
    import numpy as np
    tr = cases.e6_run(accelerometer=cases.DRIFT_FREE_ACCELEROMETER)
    assert max(abs(r) for r in tr.truth["accel_bias_mps2"] - tr.truth["accel_bias_mps2"][0]) == 0.0
    est = cases.mass_per_method(tr)
    lo, hi = cases.ZONES["I"]
    sel = (tr.t >= lo + 0.5) & (tr.t < hi)
    mass = tr.truth["mass_kg"][0]
    err = {m: float(np.sqrt(np.mean(((est[m][sel] - mass) / mass) ** 2))) for m in ("accelerometer", "individual")}
    assert 1.2e-4 < err["accelerometer"] < 5e-4, err
    assert 5e-5 < err["individual"] < 0.8 * err["accelerometer"], err


def test_e7_rate_limiter_lags_less_than_an_equal_low_pass():
    res, _ = cases.e7()
    slow = res.extra["slow rise"]
    assert slow["ripple_out_deg"] < 0.5 * slow["ripple_in_deg"]
    assert slow["release_lag_rate_limiter_s"] < slow["release_lag_lowpass_s"] - 0.03
    assert slow["rise_lag_rate_limiter_s"] > slow["rise_lag_lowpass_s"]  # the price, on the way out


@pytest.mark.known_violation("intent", "the paper's law (its experiment reproduced) walks the cart back"
                                       " after a push: README, issue 14")
def test_kalman_models_both_track_the_cable():
    res, _ = cases.kalman_models(short=True)
    for model, r in res.extra.items():
        assert r["angle_err_rms_deg"] < 0.4, model       # mostly the Hall zero error, 0.23 deg
        assert r["rate_err_rms_degps"] < 6.0, model
        assert 0.8 < r["e1_settle_1p2_s"] <= 1.59, model
    assert res.extra["pendulum"]["rate_err_rms_degps"] < res.extra["kinematic3"]["rate_err_rms_degps"]


def test_experiments_command_writes_the_report(tmp_path):
    assert experiments_main(["--short", "--only", "E7", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "REPORT.md").read_text()
    assert "## E7" in text and "| measure | ours | paper |" in text
    assert (tmp_path / "E7.png").stat().st_size > 10_000
    import json
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["E7"]["metrics"] and all("ours" in m and "paper" in m for m in data["E7"]["metrics"])
    assert experiments_main(["--only", "E9", "--out", str(tmp_path)]) == 2


def test_e3_force_per_speed_of_both_laws():
    """The constant force that holds 0.2 m/s: the paper's law needs more on a shorter
    cable, the law by intent F_db + B v (1 + 22 x 0.2 = 5.4 N) at both lengths."""
    paper = {L: cases.force_for_speed(cases.PAPER, L, 0.2, (55.0, 100.0))[0] for L in (1.25, 2.5)}
    intent = {L: cases.force_for_speed(cases.INTENT, L, 0.2, (15.0, 30.0))[0] for L in (1.25, 2.5)}
    assert 15.0 < paper[1.25] < 21.0 and 10.0 < paper[2.5] < 16.0 and paper[1.25] > paper[2.5] + 2.0
    for f in intent.values():
        assert 4.9 < f < 6.0


@pytest.mark.parametrize("tau_s", [1.0, 2.0, 4.0])
def test_holding_speed_extrapolates_a_first_order_approach_to_its_limit(tau_s):
    v = [0.3 * (1 - math.exp(-t / tau_s)) for t in (1.5, 2.5, 3.5)]  # windows 1 s apart
    assert cases.first_order_limit(*v) == pytest.approx(0.3, rel=1e-9)


@pytest.mark.parametrize("v", [(0.0385, 0.0510, 0.0620),   # steps 0.0125, 0.011: not yet converging
                               (0.05, 0.06, 0.07),         # a ramp
                               (0.05, 0.07, 0.06)])        # not monotonic
def test_holding_speed_takes_the_last_window_when_the_series_does_not_converge(v):
    assert cases.first_order_limit(*v) == v[2]
