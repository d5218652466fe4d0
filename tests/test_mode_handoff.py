"""Hand-offs between the horizontal laws: nobody touches the payload, so a change of mode moves
nothing. The controller blends the law it leaves out over BLEND_TIME_S; what it blends from must
be what that law asks for, not one period's jitter of it (at rest the cart jitters at the cable
vibration's 9 Hz by up to about 1 m/s^2 on a light payload)."""
import math

import numpy as np
import pytest

from firmware.config import Config
from firmware.control import gains
from firmware.control.horizontal import AUTONOMOUS, BLEND_TIME_S, COOPERATION, AxisController
from firmware.control.limits import AxisLimits
from hil_sim.experiments import common
from hil_sim.lockstep import Lockstep

DT = 0.002
CFG = Config()
JITTER_HZ = 9.0


def _controller() -> AxisController:
    lim, h = CFG.limits, CFG.horizontal
    limits = AxisLimits(lim.velocity_max_mps, lim.acceleration_max_mps2, 0.1, 3.0,
                        CFG.safety.stop_deceleration_mps2, lim.reaction_time_s)
    return AxisController(limits, DT, h.cart_position_gain_per_s, h.reference_tau_s, h.reference_shaper,
                          CFG.geometry.cable_length_max_m, h.baseline_lowpass_hz)


def _switch(first: str, phase: float, settle_s: float = 2.0, jitter_rad: float = 0.004,
            coop_feedforward=lambda t: 0.0):
    """A cart at rest at x = 1 m under a law that jitters (its angle a 9 Hz tone, as the cable's
    vibration is), switched to the other law at ``phase`` of the tone; the other law sees a
    still cable. Returns (the demanded accelerations before the switch, the cart's speed
    BLEND_TIME_S after it, the accelerations across the switch, the cart's furthest from where
    it was at the switch during the blend)."""
    L = 1.3
    coop, auto = gains(L, CFG)
    ctl = _controller()
    x, v = 1.0, 0.0
    ctl.reset(x, v)
    n0 = round(settle_s / DT) + round(phase / JITTER_HZ / DT)
    accels, speeds, x_switch, excursion = [], [], x, 0.0
    for k in range(n0 + round(BLEND_TIME_S / DT)):
        t = k * DT
        th = jitter_rad * math.sin(2 * math.pi * JITTER_HZ * t)
        rate = jitter_rad * 2 * math.pi * JITTER_HZ * math.cos(2 * math.pi * JITTER_HZ * t)
        before = k < n0
        law = first if before else (COOPERATION if first == AUTONOMOUS else AUTONOMOUS)
        if law == AUTONOMOUS:
            # autonomous sees the jitter while it runs; cooperation (by intent) sees a still cable
            cmd = ctl.step(AUTONOMOUS, coop, auto, th if before else 0.0, rate if before else 0.0, x, v, 1.0, L)
        else:
            ff = coop_feedforward(t) if before else 0.0
            ang = (th, rate) if before else (0.0, 0.0)
            cmd = ctl.step(COOPERATION, coop, auto, *ang, x, v, 1.0, L, v if before else 0.0, ff,
                           autonomous_angle=(th, rate))
        v, x = cmd, x + cmd * DT
        if before:
            x_switch = x
        else:
            excursion = max(excursion, abs(x - x_switch))
        accels.append(ctl.a_d)
        speeds.append(v)
    return np.array(accels[:n0]), speeds[-1], np.array(accels[n0 - 5:n0 + 5]), excursion


def test_leaving_autonomous_its_law_is_blended_out_as_it_is_now_not_as_it_was_last():
    """From autonomous to cooperation at rest: whatever the phase of the jitter at the switch,
    the cart is at rest after the blend. Held at the last sample of autonomous' acceleration, the
    blend added up to BLEND_TIME_S / 2 times that sample of speed (30 kg on 1.3 m after a move:
    the cart lurched 15 mm)."""
    ends = []
    for phase in np.linspace(0.0, 1.0, 8, endpoint=False):
        before, end, _, excursion = _switch(AUTONOMOUS, phase)
        assert np.ptp(before[-200:]) > 0.5  # the jitter is there: up to 1 m/s^2 between periods
        ends.append(end)
        assert excursion < 0.002
    assert np.max(np.abs(ends)) < 0.01, ends


def test_leaving_cooperation_the_blend_starts_from_its_mean_acceleration():
    """From cooperation to autonomous at rest: the blend starts from what cooperation asked on
    average, so the jitter's phase at the switch does not set the cart moving."""
    worst = 0.0
    for phase in np.linspace(0.0, 1.0, 8, endpoint=False):
        before, _, _, excursion = _switch(COOPERATION, phase, jitter_rad=0.0,
                                          coop_feedforward=lambda t: 1.0 * math.sin(2 * math.pi * JITTER_HZ * t))
        assert np.ptp(before[-200:]) > 1.5
        worst = max(worst, excursion)
    # (the cart jitters +-18 mm/s at the switch, which autonomous brakes: 1.2-3.7 mm; held at
    # cooperation's last acceleration, up to 9.3 mm)
    assert worst < 0.005, worst


def test_leaving_cooperation_while_it_accelerates_the_acceleration_does_not_step():
    """The blend is still a blend: a sustained acceleration is carried on and faded out, not
    dropped in one period (the mean follows it). (The autonomous law it blends into brakes the
    moving cart hard, its reference the cart's position at the switch: from the first period
    after it, 1/150 of that law's demand comes in a period.)"""
    _, _, across, _ = _switch(COOPERATION, 0.0, settle_s=1.0, jitter_rad=0.0,
                           coop_feedforward=lambda t: 0.5 if t > 0.2 else 0.0)
    assert across[4] == pytest.approx(0.5, abs=0.01)  # it was accelerating
    assert across[5] > 0.3  # and the switch starts from that (the mean over 0.8 s at 0.5: 0.47)
    assert np.max(np.abs(np.diff(across))) < 0.2


def _handoff(mass_kg, length_m, seed, first, second, x0, target_x, seconds=9.0, at_s=7.0):
    scn = common.scenario("handoff", length_m, seconds, seed, payload={"mass_kg": mass_kg}, gantry={"x_m": x0, "y_m": 1.5},
                          pendant_events=[{"at_s": 0.8, "mode": first, "target_x_m": target_x, "target_y_m": 1.5},
                                          {"at_s": at_s, "mode": second, "target_x_m": target_x, "target_y_m": 1.5}])
    ls = Lockstep(scn, common.config())
    rec = ls.run(seconds)
    t = np.array([r["t_s"] for r in rec.truth])
    k = np.searchsorted(t, at_s)
    cart = np.array([[r["x_m"], r["y_m"]] for r in rec.truth])[k:]
    payload = np.array([[r["px_m"], r["py_m"]] for r in rec.truth])[k:]
    return np.ptp(cart, axis=0).max(), np.ptp(payload, axis=0).max()


@pytest.mark.parametrize("mass_kg,length_m,seed", [(30, 1.3, 2), (30, 1.3, 3), (30, 1.3, 5), (10, 2.8, 1),
                                                   (45, 0.8, 2), (20, 2.0, 4), (10, 0.8, 3), (45, 2.8, 1),
                                                   (10, 1.85, 4)])
def test_cooperation_taken_over_after_an_autonomous_move_moves_nothing(mass_kg, length_m, seed):
    """Moved to x = 2.4 m, at rest, then cooperation, untouched (helper-29's case: 30 kg on 1.3 m
    lurched 5-15 mm within 0.2 s, up to 74 mm/s): the payload stays, and the cart within the
    jitter it has at rest (on 10 kg at 2.8 m a range of 4-5 mm in cooperation). The intent check
    judges every run of the suite; this also bounds the cart. (The move's tail at 2.8 m lasts
    past 7 s: the payload at 4.6 mm/s, carried on; the hand-off is at 9 s.)"""
    cart, payload = _handoff(mass_kg, length_m, seed, "autonomous", "cooperation", 1.6, 2.4, seconds=11.0, at_s=9.0)
    assert cart < (0.008 if mass_kg < 15 else 0.005) and payload < 0.004, (cart, payload)


@pytest.mark.parametrize("mass_kg,length_m,seed", [(10, 2.8, 1), (10, 2.8, 2), (45, 2.5, 1), (30, 1.3, 3),
                                                   (10, 1.85, 4), (20, 2.8, 3)])
def test_autonomous_taken_over_from_cooperation_at_rest_holds_the_payload(mass_kg, length_m, seed):
    """Cooperation at rest, then autonomous to where the cart is: the payload stays (10 kg on
    2.8 m moved 5-8 mm, the cart 11-12, when the blend started from one sample of cooperation's
    jitter)."""
    cart, payload = _handoff(mass_kg, length_m, seed, "cooperation", "autonomous", 1.6, 1.6,
                                seconds=8.0, at_s=5.0)
    assert payload < 0.0045 and cart < (0.008 if mass_kg < 15 else 0.005), (cart, payload)


def _after_a_stopped_move(mass_kg, length_m, seed, operator=(), seconds=12.0):
    """An autonomous move stopped by the dead-man (the payload left swinging 150-200 mm about the
    stopped cart), then cooperation at 3.5 s: the cart's position at the switch and the record."""
    scn = common.scenario("swinging", length_m, seconds, seed, payload={"mass_kg": mass_kg},
                          gantry={"x_m": 1.6, "y_m": 1.5}, operator=list(operator),
                          pendant_events=[{"at_s": 0.8, "mode": "autonomous", "target_x_m": 2.5, "target_y_m": 1.5},
                                          {"at_s": 2.0, "deadman": "off"},
                                          {"at_s": 3.0, "deadman": "on", "mode": "idle"},
                                          {"at_s": 3.5, "mode": "cooperation"}])
    ls = Lockstep(scn, common.config())
    rec = ls.run(seconds)
    t = np.array([r["t_s"] for r in rec.truth])
    x = np.array([r["x_m"] for r in rec.truth])
    px = np.array([r["px_m"] for r in rec.truth])
    k = np.searchsorted(t, 3.5)
    return t, x, px, k, rec


@pytest.mark.parametrize("mass_kg,length_m,seed", [(25, 1.6, 4), (15, 1.0, 4), (45, 1.85, 4), (45, 1.2, 1),
                                                   (10, 2.8, 2)])
def test_cooperation_taken_over_with_the_payload_swinging_brings_it_to_rest_where_it_swung(mass_kg, length_m, seed):
    """helper-30: cooperation pressed while the payload swings (an autonomous move's dead-man
    stop left it swinging 150-200 mm): the law by intent has no position, and its sway loop alone
    brought the payload to rest 170-310 mm from where it swung about, the crane travelling as far
    by itself. Now the cart is held at the swing's centre while the swing dies out: the payload
    ends within millimetres of it, at rest."""
    t, x, px, k, rec = _after_a_stopped_move(mass_kg, length_m, seed)
    swing = np.max(np.abs(px[k - 800:k] - x[k - 800:k]))
    assert swing > 0.1  # it did swing
    assert abs(px[-1] - x[k]) < 0.008, (px[-1], x[k])
    assert np.ptp(px[-500:]) < 0.002 and abs(px[-1] - x[-1]) < 0.002  # at rest, under the cart
    assert not [e for _, e in rec.events if "fault" in e]


def test_a_push_during_the_swing_hold_is_followed():
    """While the cart is held at the swing's centre, a clear push hands it back to him: the
    payload goes his way (as at the wall hold: repush_force_N for 0.5 s)."""
    push = [{"kind": "steady", "start_s": 4.5, "duration_s": 2.5, "force_x_N": 12.0}]
    t, x, px, k, _ = _after_a_stopped_move(45, 1.6, 4, operator=push)
    t2, x2, px2, k2, _ = _after_a_stopped_move(45, 1.6, 4)
    assert px[-1] - px2[-1] > 0.3  # followed, where untouched it stays


@pytest.mark.parametrize("length_m", [0.8, 1.6, 2.8])
def test_the_swing_amplitude_is_a_swings_not_a_leans_nor_the_vibrations(length_m):
    """SwingAmplitude: a swing at the pendulum's frequency reads its amplitude (within 20 %); a
    steady lean (a hand, an offset) reads nothing once a pendulum's period or two has passed; the
    cable's 9 Hz vibration of 0.05 deg and a Hall's noise read millimetres at most."""
    from firmware.estimation.cable_angle import SwingAmplitude
    from firmware.units import G
    w = math.sqrt(G / length_m)
    rng = np.random.default_rng(3)
    period = 2 * math.pi / w
    for kind in ("swing", "lean", "noise"):
        amp = SwingAmplitude(1.0, DT)
        reads = []
        for k in range(round(6 * period / DT)):
            t = k * DT
            theta = {"swing": 0.05 / length_m * math.sin(w * t),  # 50 mm
                     "lean": 0.03 / length_m,  # 30 mm of lean
                     "noise": 0.05 * math.pi / 180 * math.sin(2 * math.pi * 9.0 * t) + 0.0005 * rng.standard_normal()}[kind]
            reads.append(amp.step(theta, length_m))
        late = np.array(reads[round(3 * period / DT):])
        if kind == "swing":
            assert 0.04 < late.min() and late.max() < 0.06, (late.min(), late.max())
        elif kind == "lean":
            assert late.max() < 0.003
        else:
            assert late.max() < 0.003
