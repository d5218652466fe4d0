"""Tests that pin behaviour (issue 17): each asserts a configured threshold at its limit
and one step past it, and what it does to the commands, where a hand-made defect in
the decision went through the rest of the suite (only the exact golden replay, which
a re-record washes out, saw some of them).

The cycle is run pure (``firmware.cycle.step`` around the small plant of
``simplant``), every threshold read from the configuration."""
import dataclasses
import math
from pathlib import Path

import can
import pytest
from simplant import Harness

from drivers.codec import Codec
from drivers.frames import CW_ENABLE_OPERATION, CW_SHUTDOWN, CableAngle, FirmwareMode, ModeRequest, StatusWord
from firmware import config as cfgmod
from firmware.cycle import initial_state
from firmware.estimation import estimate
from firmware.safety import Fault
from firmware.units import G

DT = 0.002
DEG = math.pi / 180
CFG = cfgmod.Config()
GOLDEN = Path(__file__).resolve().parent / "data" / "golden"
TRACE = GOLDEN / "hil_coop.log.gz"


def _run_recording(h, cycles):
    """Run ``cycles`` periods; per period (mode, faults, commands, control words)."""
    rows = []
    for _ in range(cycles):
        h.run(1)
        rows.append((h.mode, h.state.faults, tuple(c.target_velocity_mps for c in h.outputs.commands),
                     tuple(c.control_word for c in h.outputs.commands)))
    return rows


def _idle_with_a_mass():
    """Start-up done and the mass estimated (float may be asked for)."""
    h = Harness(length_m=1.25)
    settle = round(h.config.mass.settle_time_s / DT)
    assert h.run(3000, until=lambda hh: hh.mode == FirmwareMode.IDLE and hh.state.mass.updates > settle + 10)
    return h


def _cooperating():
    h = Harness(length_m=1.25)
    h.start(ModeRequest.COOPERATION)
    h.run(50)
    assert h.mode == FirmwareMode.COOPERATION and h.state.faults == 0
    return h


# -- D1: mode and float requests need the dead-man -------------------------------------
REQUESTS = {"cooperation": ("mode_request", ModeRequest.COOPERATION, FirmwareMode.COOPERATION),
            "autonomous": ("mode_request", ModeRequest.AUTONOMOUS, FirmwareMode.AUTONOMOUS),
            "float": ("float_request", True, FirmwareMode.FLOAT_ONLY)}


@pytest.mark.parametrize("what", REQUESTS)
def test_a_request_pressed_with_the_dead_man_released_enables_nothing(what):
    """Pressed once the crane is ready (not held from power-up: the press is what a
    request acts on), without the dead-man: the crane stays idle, every drive
    disabled and sent 0, every period; the same press with the dead-man does act."""
    field, value, mode = REQUESTS[what]
    h = _idle_with_a_mass()
    h.plant.deadman = False
    h.run(5)
    setattr(h.plant, field, value)
    rows = _run_recording(h, 300)
    assert all(m == FirmwareMode.IDLE for m, _, _, _ in rows), sorted({m.name for m, _, _, _ in rows})
    assert all(cmd == (0.0, 0.0, 0.0) for _, _, cmd, _ in rows)
    assert all(w != int(CW_ENABLE_OPERATION) for _, _, _, words in rows for w in words)
    # released and pressed again with the dead-man: the request acts (the test can fail)
    setattr(h.plant, field, type(value)(0))
    h.run(5)
    h.plant.deadman = True
    h.run(5)
    setattr(h.plant, field, value)
    rows = _run_recording(h, 100)
    assert rows[-1][0] == mode
    assert all(w == int(CW_ENABLE_OPERATION) for w in rows[-1][3])


# -- D2: a fault reset acts on the button's press, not on its level --------------------
def test_a_fault_reset_acts_on_the_press_not_on_a_held_button():
    """A latched wall breach; the reset button pressed while the cause is there and held
    while it goes: nothing clears, at any period; released and pressed again, the reset
    clears it at once and the crane homes again, the drives disabled meanwhile."""
    h = _cooperating()
    h.tamper = lambda inp: dataclasses.replace(
        inp, drive_x=dataclasses.replace(inp.drive_x, position_m=h.config.geometry.workspace_x_m + 0.1))
    assert h.run(2000, until=lambda hh: hh.mode == FirmwareMode.FAULT)
    h.plant.fault_reset = True  # pressed with the cause still there
    rows = _run_recording(h, 20)
    h.tamper = None  # the cause goes, the button still held
    rows += _run_recording(h, 1500)  # (the leaky position check drains too)
    cleared = next((k for k, (m, f, _, _) in enumerate(rows) if m != FirmwareMode.FAULT or not f & Fault.WALL_BREACH),
                   None)
    assert cleared is None, f"cleared {cleared} periods into a held press: {rows[cleared][0].name}, " \
                            f"{Fault(rows[cleared][1])!r}"
    # (the press is passed on to the drives as their fault reset; never an enable)
    assert all(cmd == (0.0, 0.0, 0.0) and int(CW_ENABLE_OPERATION) not in words for _, _, cmd, words in rows)
    assert all(words == (int(CW_SHUTDOWN),) * 3 for _, _, _, words in rows[1:])
    h.plant.fault_reset = False
    rows = _run_recording(h, 5)
    assert all(m == FirmwareMode.FAULT for m, _, _, _ in rows)
    h.plant.fault_reset = True  # a new press: acts in its period
    h.run(1)
    assert h.mode == FirmwareMode.STARTUP and h.state.faults == 0
    h.run(1)
    assert h.mode == FirmwareMode.STARTUP and not h.state.winch.homed
    assert all(c.control_word == int(CW_SHUTDOWN) for c in h.outputs.commands)


# -- D6: the E2E error bucket trips at its configured limit -----------------------------
def test_the_e2e_bucket_trips_at_its_limit_and_not_before():
    """[safety] e2e_error_limit errors, one a period, trip E2E_ERRORS, one fewer does
    not; the trip stops the crane in that period (the stop ramp, then disabled)."""
    limit = CFG.safety.e2e_error_limit
    h = _cooperating()
    h.tamper = lambda inp: dataclasses.replace(inp, e2e_errors=1)
    rows = _run_recording(h, limit - 1)
    assert not any(f & Fault.E2E_ERRORS for _, f, _, _ in rows)
    assert all(m == FirmwareMode.COOPERATION for m, _, _, _ in rows)
    h.tamper = None
    rows = _run_recording(h, 50)  # the bucket leaks one per e2e_leak_cycles: still below
    assert not any(f & Fault.E2E_ERRORS for _, f, _, _ in rows)
    h.tamper = lambda inp: dataclasses.replace(inp, e2e_errors=1)
    h.run(1)  # the limit reached
    assert h.state.faults & Fault.E2E_ERRORS and h.mode == FirmwareMode.CONTROLLED_STOP, \
        f"{limit} errors: {Fault(h.state.faults)!r}, {h.mode.name}"
    h.tamper = None
    rows = _run_recording(h, 2000)
    assert rows[-1][0] == FirmwareMode.FAULT and rows[-1][2] == (0.0, 0.0, 0.0)
    assert rows[-1][3] == (int(CW_SHUTDOWN),) * 3


def test_one_error_less_than_the_limit_at_once_is_no_fault_the_limit_is():
    limit = CFG.safety.e2e_error_limit
    for errors, trips in ((limit - 1, False), (limit, True)):
        h = _cooperating()
        h.tamper = lambda inp, n=errors: dataclasses.replace(inp, e2e_errors=n)
        h.run(1)
        assert bool(h.state.faults & Fault.E2E_ERRORS) == trips, (errors, Fault(h.state.faults))
        assert h.mode == (FirmwareMode.CONTROLLED_STOP if trips else FirmwareMode.COOPERATION)


# -- D7: a drive that leaves operation enabled: the configured detection time ----------
def test_a_drive_off_by_itself_is_a_fault_after_exactly_its_configured_cycles():
    """[safety] drive_enable_cycles periods of a drive not in operation enabled while it
    should be are tolerated (enabling takes a moment); the next is DRIVE_FAULT and the
    controlled stop begins in that period, at the stop deceleration, then disabled."""
    n = CFG.safety.drive_enable_cycles
    h = _cooperating()
    h.displace((3 * DEG, 0.0))  # a push: the cart moves
    h.run(100)
    assert abs(h.outputs.commands[0].target_velocity_mps) > 0.01
    h.tamper = lambda inp: dataclasses.replace(inp, drive_z=dataclasses.replace(
        inp.drive_z, status_word=int(StatusWord.SWITCH_ON_DISABLED | StatusWord.VOLTAGE_ENABLED)))
    rows = _run_recording(h, n)
    assert not any(f & Fault.DRIVE_FAULT for _, f, _, _ in rows)
    assert all(m == FirmwareMode.COOPERATION for m, _, _, _ in rows)
    before = h.outputs.commands[0].target_velocity_mps
    rows = _run_recording(h, 1)
    assert h.state.faults & Fault.DRIVE_FAULT and h.mode == FirmwareMode.CONTROLLED_STOP, \
        f"no drive fault {n + 1} periods off: {Fault(h.state.faults)!r}, {h.mode.name}"
    rows += _run_recording(h, 1500)
    decel = CFG.safety.stop_deceleration_mps2
    x = [before] + [cmd[0] for _, _, cmd, _ in rows]
    assert all(abs(b) <= abs(a) and abs(a - b) <= decel * DT + 1e-9 for a, b in zip(x, x[1:]))
    assert rows[-1][0] == FirmwareMode.FAULT and rows[-1][3] == (int(CW_SHUTDOWN),) * 3


# -- D8: a replay whose commands differ from the recording, either way, diverges --------
def _shifted_excerpt(tmp_path, lsb_steps, cycles=300):
    """The golden trace's first ``cycles`` periods with every recorded X command moved
    by ``lsb_steps`` counts per second of its RPDO1 (re-encoded), in m/s one count is
    1 / counts_per_m_x."""
    from drivers.frames import DrivePdoCommand
    from drivers.tracelog import TraceWriter, read_trace

    codec = Codec()
    spec, lsb = codec.specs["DRIVE_X_CMD"], 1.0 / cfgmod.load(GOLDEN / "site.toml").drives.counts_per_m_x
    frames = read_trace(TRACE)
    syncs = [i for i, m in enumerate(frames) if m.arbitration_id == 0x80]
    path = tmp_path / "shifted.log"
    with TraceWriter(path) as w:
        for m in frames[: syncs[cycles]]:
            if m.arbitration_id == spec.frame_id:
                cmd, counter = codec.decode(spec, m.data)
                moved = DrivePdoCommand(cmd.control_word, cmd.target_velocity + lsb_steps)
                m = can.Message(
                    timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False,
                    data=codec.encode("DRIVE_X_CMD", moved, counter=counter), channel=m.channel)
            w.write(m)
    (tmp_path / "shifted.meta.json").write_bytes((GOLDEN / "hil_coop.meta.json").read_bytes())
    return path, lsb, GOLDEN / "site.toml"


@pytest.mark.parametrize("steps", [2, -2])
def test_a_replay_differing_from_the_recording_either_way_diverges(tmp_path, steps):
    """Recorded commands 2 units of the wire's scale above ours (ours lower) or below:
    the comparison's largest X difference is those 2 units, and it diverges at a
    tolerance under it, not at one above it."""
    from firmware import replay

    path, lsb, site = _shifted_excerpt(tmp_path, steps)
    cfg = cfgmod.load(site)
    cmp, _ = replay.offline(str(path), cfg, None, None, 1.5 * lsb, report=lambda *a, **k: None)
    assert cmp.compared > 250
    assert cmp.max_diff["x_mps"] == pytest.approx(abs(steps) * lsb, rel=1e-6)
    assert cmp.diverged(1.5 * lsb) and "x_mps" in cmp.first_divergence
    assert not cmp.diverged(2.5 * lsb)
    assert cmp.max_diff["y_mps"] == 0.0 and cmp.max_diff["z_mps"] == 0.0


# -- G1, G4: the angle's Kalman filter as the cycle's axis runs it ------------------------
COUNT = 2 * math.pi / 4000


def _homed_axis(config=CFG):
    ax = initial_state(config).carts[0]  # X: theta1
    for _ in range(round(config.angle_sensor.homing_time_s / DT) + 5):
        ax.estimate_angle(CableAngle(0.0, 0.0, 0.0, 0.0), 0.0, 1.35)
    assert ax.homed
    return ax


def test_the_hall_reading_weighs_in_the_fused_angle_by_the_configured_noises():
    """Encoder at 0, Hall held at +1 deg: the fused angle settles at the weighted mean
    the configured noises give, 1 deg x s_enc^2 / (s_enc^2 + s_hall^2) (0.0075 deg as
    shipped), not on the encoder alone. (The encoders' zero held as homed: after homing it
    follows the Hall over zero_track_time_s, which would take the whole degree in.)"""
    cfg = cfgmod.from_dict({"angle_sensor": {"zero_track_time_s": 0.0}}, "test")
    ax = _homed_axis(cfg)
    k = CFG.kalman
    share = k.encoder_noise_deg ** 2 / (k.encoder_noise_deg ** 2 + k.hall_noise_deg ** 2)
    for _ in range(1000):
        theta, _, _, _ = ax.estimate_angle(CableAngle(0.0, 0.0, 1.0 * DEG, 0.0), 0.0, 1.35)
    assert theta == pytest.approx(share * DEG, rel=0.01)


def test_a_missing_angle_frame_is_bridged_by_the_prediction():
    """A 5 deg swing through vertical (its fastest), four frames missing (below the
    sensor timeout): every period of the gap the angle moves on as the swing does
    (within 10 % of its change), and stays on it; without a prediction it would stand."""
    ax = _homed_axis()
    L, amp = 1.35, 5 * DEG
    w = math.sqrt(G / L)
    true = [amp * math.sin(w * k * DT) for k in range(3000)]
    gap = next(k for k in range(2000, 3000) if true[k - 1] < 0.0 <= true[k])  # upward zero crossing
    est = []
    for k, th in enumerate(true[: gap + 4]):
        frame = None if k >= gap else CableAngle(round(th / COUNT) * COUNT, 0.0, th, 0.0)
        est.append(ax.estimate_angle(frame, 0.0, L)[0])
    for k in range(gap, gap + 4):
        moved, should = est[k] - est[k - 1], true[k] - true[k - 1]
        assert moved == pytest.approx(should, rel=0.1), (k - gap, moved, should)
        assert abs(est[k] - true[k]) < 0.2 * (true[gap + 3] - true[gap - 1])


# -- G2: the fusion's weights are the configured sigmas, each on its own term -------------
def test_the_fusion_shares_the_accelerometers_residual_by_the_configured_sigmas():
    """At rest (no centripetal term), the accelerometer 0.3 m/s^2 off the other terms: the
    fusion moves the individual estimate towards it by the share 1 - s5^2 / sum(s_i^2)
    of the residual (eq. 29-31 with the [vertical] sigmas, 0.61 as shipped; the centripetal
    term's share scaled by L_p / L_a, eq. 31)."""
    h = Harness(length_m=1.25)
    assert h.run(2000, until=lambda hh: hh.mode == FirmwareMode.IDLE)
    v = h.config.vertical
    sig2 = [s * s for s in (v.sigma_e1_mps2, v.sigma_e2_mps2, v.sigma_e3_mps2, v.sigma_e4_mps2, v.sigma_e5_mps2)]
    inp = h.plant.inputs()
    acc = dataclasses.replace(inp.accelerometer, accel_z_mps2=-G + 0.3)
    est = estimate(h.state, dataclasses.replace(inp, accelerometer=acc), h.config)
    e5 = acc.accel_z_mps2 / v.accel_axial_gain - est.accel_bias_mps2
    a_ind, a_fus = est.payload_accel_by_method["individual"], est.payload_accel_by_method["fusion"]
    ratio = est.payload_length_m / h.config.geometry.accel_distance_m
    share = (sig2[0] + ratio * sig2[1] + sig2[2] + sig2[3]) / sum(sig2)
    assert abs(a_ind - e5) > 0.2
    assert (a_ind - a_fus) / (a_ind - e5) == pytest.approx(share, rel=1e-4)


# -- G3: the mass estimate forgets at the configured rate ----------------------------------
@pytest.mark.parametrize("forgetting", [CFG.mass.forgetting_factor, 0.99, 1.0])
def test_the_mass_estimate_forgets_old_data_at_the_configured_factor(forgetting):
    """45 kg for 1000 periods, then 30 kg for 250: the estimate weighs each sample by
    lambda^age, lambda being [mass] forgetting_factor (least squares with forgetting)."""
    cfg = cfgmod.from_dict({"mass": {"forgetting_factor": forgetting}}, "test")
    rls = initial_state(cfg).mass
    n_old, n_new = 1000, 250
    for _ in range(n_old):
        rls.update(45.0 * G, -G)
    for _ in range(n_new):
        rls.update(30.0 * G, -G)
    lam = forgetting
    w_old = sum(lam ** (n_new + i) for i in range(n_old))
    w_new = sum(lam ** i for i in range(n_new))
    assert rls.mass_kg == pytest.approx((45.0 * w_old + 30.0 * w_new) / (w_old + w_new), abs=0.01)


# -- G5: the cart controller's zero-order hold (eq. 15-16) -------------------------------
def test_the_cart_controller_integrates_its_acceleration_by_zero_order_hold():
    """A constant demanded acceleration a from rest, the cart held: after n periods
    v_d = a n dt and x_d = x0 + a (n dt)^2 / 2 exactly (eq. 15-16), and the command is
    v_d + k_p (x_d - x) with the configured k_p."""
    from firmware.control.gains import Gains

    ctl = initial_state(CFG).carts[0].controller
    x0, a = 1.65, 0.25 * CFG.limits.acceleration_max_mps2
    ctl.reset(x0, 0.0)
    push = Gains(0.0, 0.0, 1.0, 0.0)  # u = theta: the angle fed is the acceleration asked for
    for n in range(1, 21):
        v = ctl.step("cooperation", push, push, a, 0.0, x0, 0.0, x0)
        t = n * DT
        assert ctl.v_d == pytest.approx(a * t, rel=1e-9)
        assert ctl.x_d - x0 == pytest.approx(0.5 * a * t * t, rel=1e-9)
        assert v == pytest.approx(a * t + CFG.horizontal.cart_position_gain_per_s * 0.5 * a * t * t, rel=1e-9)
