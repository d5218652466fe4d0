"""Float: a person lifting or lowering through a compliant arm sees a smooth payload
speed (overshoot <= 15 %, no second peak above 5 %), 45 and 15 kg, two cable lengths.

Second peak: once the speed has reached 95 % of the target and come down by 5 % of
the target from its running maximum, any later maximum of the speed above 1.05 x
target while he still pushes. The speed is averaged over 0.1 s first: jitter of the
force estimate faster than that (about 1-2 % of 0.2 m/s rms at 45 kg) is no swing a
person sees.
"""
import numpy as np
import pytest

from hil_sim.experiments.cases import COOPERATION_AT_S, person
from hil_sim.experiments.common import config, run, scenario
from hil_sim.operator_model import Operator
from hil_sim.scenario import OperatorAction

START_S = 3.5


def _lift(speed, mass_kg, payload_length_m, push_s):
    scn = scenario("float_smooth", payload_length_m, START_S + push_s + 0.3, 16,
                   operator=[person("z", speed, START_S, push_s, max_force_N=120.0, arm=True)], payload={"mass_kg": mass_kg},
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"},
                                   {"at_s": 2.5, "float_on": "on"}])
    return run(scn, config())  # raises on any fault, a payload change among them


def speed_response(t, v, target, start_s, end_s):
    """(overshoot, second peak, steady mean), all as fractions of the target."""
    sel = (t >= start_s) & (t < end_s)
    raw = v[sel] * np.sign(target) / abs(target)
    n = max(1, round(0.1 / (t[1] - t[0])))
    s = np.convolve(raw, np.ones(n) / n, mode="same")[n:-n]
    reached = np.nonzero(s >= 0.95)[0]
    assert len(reached), "the payload never reached 95 % of the speed"
    k1 = reached[0]
    came_down = np.nonzero(s[k1:] < np.maximum.accumulate(s[k1:]) - 0.05)[0]
    second = s[k1 + came_down[0]:].max() - 1 if len(came_down) else -1.0
    steady = float(np.mean(raw[t[sel] >= end_s - 0.8]))
    return float(raw.max() - 1), float(second), steady


# (speed up, L_p at the start, push s): the lifts start low, the lowerings high, and end
# before the virtual walls at the ends of the range
CASES = [(0.2, 1.75, 3.0), (0.2, 1.35, 2.4), (-0.2, 0.85, 3.0), (-0.2, 1.25, 2.4), (0.6, 1.80, 1.5),
         (-0.6, 0.85, 1.5)]


@pytest.mark.parametrize("mass_kg", [45.0, 15.0])
@pytest.mark.parametrize("speed, payload_length_m, push_s", CASES)
def test_person_sees_a_smooth_speed(speed, payload_length_m, push_s, mass_kg):
    tr = _lift(speed, mass_kg, payload_length_m, push_s)
    overshoot, second, steady = speed_response(tr.t, tr.truth["vpz_mps"], speed, START_S, START_S + push_s)
    assert overshoot <= 0.15
    assert second <= 0.05
    # 0.6 m/s is the winch's speed limit: the drive holds just below it
    assert (0.95 if abs(speed) < 0.5 else 0.94) <= steady <= 1.05
    # he lifts with the force the paper gives (E5), far from a payload change
    sel = (tr.t >= START_S) & (tr.t < START_S + push_s)
    assert np.abs(tr.truth["f_h_N"][sel]).max() < (20.0 if abs(speed) < 0.5 else 0.9 * config().mass.payload_change_N)


def _arm(**kw):
    base = dict(kind="arm", start_s=0.0, duration_s=10.0, speed_z_mps=0.2, max_force_N=500.0,
                arm_stiffness_Npm=400.0, arm_damping_Nspm=25.0, correction_gain=0.0, hand_bandwidth_hz=5.0)
    base.update(kw)
    return Operator((OperatorAction(**base),), 0.002)


def test_hand_on_a_fixed_payload_pushes_k_times_its_deflection():
    op = _arm()
    f = [op.force(k * 0.002, (0.0, 0.0, 0.0))[2] for k in range(1000)]
    # the hand at 0.2 m/s, the payload held: the spring's force grows by k x 0.2 m/s,
    # the damper adds c x 0.2 m/s
    slope = (f[999] - f[500]) / (499 * 0.002)
    assert slope == pytest.approx(400.0 * 0.2, rel=1e-3)
    # the hand is 2 / omega behind a step to 0.2 m/s (critically damped, 5 Hz): its
    # deflection 0.2 m/s x (t - 2 / omega)
    lag_s = 2 / (2 * np.pi * 5.0)
    assert f[999] == pytest.approx(400.0 * 0.2 * (999 * 0.002 - lag_s) + 25.0 * 0.2, abs=1.0)
    assert op.force(2.0, (0.0, 0.0, 0.0))[:2] == (0.0, 0.0)  # X and Y untouched


def test_payload_moving_with_the_hand_feels_no_force_and_the_arm_yields_at_its_limit():
    op = _arm()
    assert all(abs(op.force(k * 0.002, (0.0, 0.0, 0.2))[2]) < 1e-9 for k in range(500))
    op = _arm(max_force_N=30.0)
    f = [op.force(k * 0.002, (0.0, 0.0, 0.0))[2] for k in range(2000)]
    assert max(f) == pytest.approx(30.0)
    assert f[-1] == pytest.approx(30.0)
    op.force(10.5, (0.0, 0.0, 0.0))  # he lets go at the end
    assert op.force(10.6, (0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)


# -- the force filter against the rope's axial mode --------------------------------------
@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_the_force_filter_is_a_butterworth_of_its_order(order):
    from firmware.control.vertical import Butterworth
    dt, fc = 0.002, 4.0
    for f in (0.5, fc, 4 * fc):
        b = Butterworth(fc, order, dt)
        y = [b.step(np.sin(2 * np.pi * f * k * dt)) for k in range(4000)]
        gain = np.max(np.abs(y[2500:]))
        # the bilinear transform's pre-warping puts the corner exactly; far above it the
        # digital filter falls a little faster than the analogue one
        expected = 1 / np.sqrt(1 + (f / fc) ** (2 * order))
        assert gain == pytest.approx(expected, rel=0.02 if f <= fc else 0.1)
    b = Butterworth(fc, order, dt)
    b.reset(300.0)
    assert [b.step(300.0) for _ in range(3)] == pytest.approx([300.0] * 3)


def _lift_on(rope: dict, cfg: dict, mass_kg=45.0):
    scn = scenario("float_smooth", 1.75, START_S + 2.0, 16,
                   operator=[person("z", 0.2, START_S, 1.7, max_force_N=120.0, arm=True)],
                   payload={"mass_kg": mass_kg}, rope=rope,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"},
                                   {"at_s": 2.5, "float_on": "on"}])
    return run(scn, config(cfg))


def test_the_ropes_axial_mode_makes_a_first_order_8_hz_force_filter_unstable():
    """The reason for the shipped filter: 45 kg on the elastic rope, the force estimate's
    phantom (m times the payload's acceleration against the drum's through the stretch)
    through a first-order 8 Hz filter and the 6 kg admittance grows until the crane faults.
    With the drives' real timing (a synchronous RPDO takes effect at the next SYNC: one
    period more than the drives before them, which took a command the moment it came)
    that filter does not hold the rigid cable either: the lift swings (the force estimate
    between -9 and +30 N at 4 s) until the crane faults. The shipped filter lifts both
    smoothly (test_person_sees_a_smooth_speed, and the rigid cable here)."""
    old = {"float": {"force_filter_order": 1, "force_filter_hz": 8.0}}
    for rope in ({}, {"elastic": False}):
        with pytest.raises(RuntimeError, match="implausible_physics|overload"):
            _lift_on(rope, old)
    tr = _lift_on({"elastic": False}, {})
    assert speed_response(tr.t, tr.truth["vpz_mps"], 0.2, START_S, START_S + 1.7)[0] <= 0.15


def test_the_shipped_force_filter_holds_a_rope_of_half_the_stiffness():
    """Margin: a rope half as stiff (a longer run from the drum, a softer construction)
    lowers the axial mode by sqrt(2); the shipped filter still lifts smoothly."""
    tr = _lift_on({"modulus_GPa": 45.0}, {})
    overshoot, second, steady = speed_response(tr.t, tr.truth["vpz_mps"], 0.2, START_S, START_S + 1.7)
    assert overshoot <= 0.15 and second <= 0.05
    sel = tr.t > START_S
    # no axial oscillation left in the tension: its change per period stays at the noise's
    assert np.std(np.diff(tr.truth["tension_N"][sel])) < 2.0
