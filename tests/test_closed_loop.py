"""Closed loop on the simplified model (seeded sensor noise, two-sided bounds)."""
import math

import numpy as np
import pytest
from simplant import Harness

from drivers.frames import FirmwareMode, ModeRequest

DEG = math.pi / 180
DT = 0.002


def settle_time(history, start, plant_angles, limit=0.25 * DEG):
    """Seconds after ``start`` until the angle stays below ``limit``."""
    last = None
    for k, th in enumerate(plant_angles):
        if abs(th) > limit:
            last = k
    return None if last is None else (last + 1) * DT


@pytest.mark.parametrize("length,lo,hi", [(0.8, 0.5, 2.0), (1.25, 0.6, 2.2), (2.0, 0.8, 2.6),
                                          (2.5, 0.9, 3.0)])
def test_initial_angle_returns_below_a_quarter_degree(length, lo, hi):
    """The paper's law (the law by intent takes a displacement as a push: tests/test_cooperation.py)."""
    from firmware.config import Config
    h = Harness(config=Config().with_(cooperation={"law": "paper"}), length_m=length)
    h.start(ModeRequest.COOPERATION)
    h.displace((3 * DEG, -2 * DEG))
    angles = []
    for _ in range(int(6 / DT)):
        h.run(1)
        angles.append(max(abs(h.plant.theta[0]), abs(h.plant.theta[1])))
    t = settle_time(h.history, 0, angles)
    assert t is not None and lo < t < hi, t
    # and it stays there: no creep, no limit cycle
    assert max(angles[-1000:]) < 0.25 * DEG
    assert abs(h.plant.v[0]) < 0.01 and abs(h.plant.v[1]) < 0.01
    assert h.state.faults == 0


def test_without_the_sway_path_a_plain_deadband_leaves_sway_undamped():
    from firmware.config import Config
    cfg = Config().with_(angle_processing={"sway_path": False}, cooperation={"law": "paper"})
    h = Harness(config=cfg, length_m=1.25)
    h.start(ModeRequest.COOPERATION)
    h.displace((3 * DEG, 0.0))
    h.run(int(8 / DT))
    tail = [abs(s["theta1_rad"]) for _, _, _, s in h.history[-1000:]]
    assert max(tail) > 0.4 * DEG  # still swinging inside the 1 deg deadband


def test_no_creep_with_an_angle_offset_nobody_touching():
    """The paper's law: a 0.5 deg zero error inside the deadband must not make the cart drift."""
    from firmware.config import Config
    h = Harness(config=Config().with_(cooperation={"law": "paper"}), length_m=1.25)
    h.start(ModeRequest.COOPERATION)
    x0 = h.plant.x[0]
    h.tamper = lambda inp: __import__("dataclasses").replace(inp, cable_angle=__import__("dataclasses").replace(
        inp.cable_angle, theta1_enc_rad=inp.cable_angle.theta1_enc_rad + 0.5 * DEG,
        theta1_hall_rad=inp.cable_angle.theta1_hall_rad + 0.5 * DEG))
    h.run(int(20 / DT))
    assert abs(h.plant.x[0] - x0) < 0.15
    assert abs(h.plant.v[0]) < 0.003


def test_cooperation_follows_a_push():
    """A steady push (a force that holds the cable 2.5 deg out) moves the cart that
    way, within limits."""
    h = Harness(length_m=1.25)
    h.start(ModeRequest.COOPERATION)
    h.plant.force_N[0] = h.plant.mass_kg * 9.81 * math.tan(2.5 * DEG)
    h.run(int(1.5 / DT))
    v = h.history[-1][2][0]
    assert 0.05 < v <= h.config.limits.velocity_max_mps


def test_autonomous_move_reaches_the_target_without_overshoot():
    h = Harness(length_m=1.25)
    h.plant.target = (1.0, 1.075)
    h.plant.x[0] = 0.4
    h.start(ModeRequest.AUTONOMOUS)
    h.plant.target = (1.0, 1.075)
    xs = []
    for _ in range(int(8 / DT)):
        h.run(1)
        xs.append(h.plant.x[0])
    xs = np.array(xs)
    assert abs(xs[-1] - 1.0) < 0.01
    assert xs.max() - 1.0 < 0.02 * 0.6  # overshoot under 2 % of the move
    t95 = np.argmax(xs > 0.4 + 0.95 * 0.6) * DT
    assert 1.5 < t95 < 5.0  # the 0.8 s reference low-pass shapes it
    angles = [abs(a) for a in (s["theta1_rad"] for _, _, _, s in h.history[-len(xs):])]
    assert max(angles) < 4 * DEG


@pytest.mark.parametrize("law", ["intent", "paper"])
def test_switching_modes_is_bumpless(law):
    from firmware.config import Config
    h = Harness(config=Config().with_(cooperation={"law": law}), length_m=1.25)
    h.start(ModeRequest.COOPERATION)
    h.displace((3 * DEG, 0.0))
    h.run(200)
    h.plant.target = (h.plant.x[0] + 0.3, 1.075)
    h.plant.mode_request = ModeRequest.AUTONOMOUS
    start = len(h.history) - 1
    h.run(600)
    h.plant.mode_request = ModeRequest.COOPERATION
    h.run(600)
    modes = {m for m, _, _, _ in h.history[start:]}
    assert {FirmwareMode.AUTONOMOUS, FirmwareMode.COOPERATION} <= modes
    cmds = np.array([c[0] for _, _, c, _ in h.history[start - 5:]])
    acc = np.diff(cmds) / DT
    jerk = np.diff(acc) / DT
    assert np.max(np.abs(acc)) <= h.config.limits.acceleration_max_mps2 + 1e-9
    # no step in acceleration at the switches: jerk stays moderate around them
    switches = [k for k in range(1, len(h.history) - start + 4)
                if h.history[start - 5 + k][0] != h.history[start - 5 + k - 1][0]]
    assert len(switches) >= 2
    # (a step of 0.5 m/s^2 in one period would be 250 m/s^3; the law by intent's
    # feedforward of the admittance's acceleration moves it more than the paper's law)
    for k in switches:
        assert np.max(np.abs(jerk[max(0, k - 25):k + 25])) < (50.0 if law == "paper" else 100.0), k
    # elsewhere the angle's rate limiter puts kinks in K_theta theta (it is clipped,
    # then not), larger with the autonomous gains; still no step. (The law by intent
    # is not held to it: its stop after a release starts from the measured payload
    # state, a step of the reference of up to about 1 m/s^2, inside the limits.)
    if law == "paper":
        assert np.max(np.abs(jerk)) < 120.0


def test_mass_is_estimated_before_float_and_float_follows_a_lift():
    h = Harness(length_m=1.25, mass_kg=30.0)
    h.start(ModeRequest.COOPERATION)
    h.run(400)
    assert h.state.mass.mass_kg == pytest.approx(30.0, abs=0.5)
    assert h.outputs.status.mass_est_kg == pytest.approx(30.0, abs=0.5)
    h.plant.float_request = True
    import dataclasses
    # the operator lifts with 15 N: the load cell reads less
    h.tamper = lambda inp: dataclasses.replace(inp, load_cell=dataclasses.replace(
        inp.load_cell, tension_N=inp.load_cell.tension_N - 15.0))
    h.run(int(1 / DT))  # (0.24 m up: still clear of the top of the float range)
    assert h.state.float_active
    v = h.history[-1][2][2]
    b = h.config.float.virtual_damping_Nspm
    f = 15.0 - h.config.float.force_deadband_N
    assert v == pytest.approx(-f / b, rel=0.1)  # winch shortens the cable at f / B_v
    h.tamper = lambda inp: dataclasses.replace(inp, load_cell=dataclasses.replace(
        inp.load_cell, tension_N=inp.load_cell.tension_N + 15.0))
    h.run(int(2 / DT))
    assert h.history[-1][2][2] == pytest.approx(f / b, rel=0.1)  # and lowers when pushed down


def test_step_refuses_a_configuration_its_state_was_not_built_from():
    """The per-axis objects keep the parameters they were built with: a different
    configuration given to step would be half used. It is refused instead."""
    from firmware import config as cfgmod
    from firmware.cycle import initial_state, step
    from firmware.inputs import CycleInputs

    a = cfgmod.load()
    state = initial_state(a)
    step(state, CycleInputs(cycle=0), a)
    with pytest.raises(ValueError, match="another configuration"):
        step(state, CycleInputs(cycle=1), a.with_(horizontal={"zeta": 0.5}))
