"""Commissioning (crane-calibrate): the calibration core against the simulator's
sensors, the command on a bus, and the firmware with the result applied."""
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.bus import BusConfig, open_bus
from drivers.dbc import PERIOD_S
from drivers.frames import CableAngle, WinchSensor
from firmware import calibrate_cli
from firmware import config as cfgmod
from firmware.calibrate import CalibrationSettings, Calibrator
from firmware.inputs import CycleInputs, hall_length_calibrated
from firmware.units import DEG
from hil_sim import scenario as scmod
from hil_sim.commissioning import STILL_S, SWING_S, commissioning_scenario, run_calibration
from hil_sim.experiments.common import config, scenario
from hil_sim.lockstep import Lockstep
from hil_sim.runner import TruthWriter
from hil_sim.runner import run as sim_run
from hil_sim.sim import Simulator

ROOT = Path(__file__).resolve().parent.parent
HALL_NOISE = scmod.AngleSensorSection().hall_noise_deg * DEG
LENGTH_NOISE_M = scmod.WinchSensorSection().hall_noise_m
N_STILL = round(STILL_S / PERIOD_S)
N_SWING = round(SWING_S / PERIOD_S)
#: five sigma of a mean of the Hall's noise over the still window (0.04 deg)
OFFSET_BOUND = 5 * HALL_NOISE / math.sqrt(N_STILL)
#: five sigma of the slope through the Hall noise over a 4 deg swing (0.002 each), with the
#: offset's error seen through the swing's small mean
GAIN_BOUND = 5 * HALL_NOISE / (4 * DEG * math.sqrt(N_SWING / 2)) + OFFSET_BOUND / (4 * DEG)
#: five sigma of the Hall length's mean (3 mm noise, 1 mm codes dithered by it)
LENGTH_BOUND = 5 * LENGTH_NOISE_M / math.sqrt(N_STILL) + 0.1e-3


def _check(result, angle: scmod.AngleSensorSection, winch: scmod.WinchSensorSection) -> None:
    assert result.ok, result.problems
    x, y = result.axes
    for got, offset, gain in ((x, angle.hall_offset1_rad, angle.hall_gain1), (y, angle.hall_offset2_rad, angle.hall_gain2)):
        assert offset - OFFSET_BOUND <= got.hall_offset_rad <= offset + OFFSET_BOUND, (got, offset)
        assert gain - GAIN_BOUND <= got.hall_gain <= gain + GAIN_BOUND, (got, gain)
        # the fit's residual is the Hall's noise: far less would be a wrong fit, more a bad sensor
        assert 0.8 * HALL_NOISE < got.residual_rad < 1.3 * HALL_NOISE
        assert got.peak_rad > 3 * DEG
    assert winch.hall_offset_m - LENGTH_BOUND <= result.length_offset_m <= winch.hall_offset_m + LENGTH_BOUND


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_core_recovers_the_datasheet_offsets_and_gains(seed):
    angle, winch = scmod.AngleSensorSection(), scmod.WinchSensorSection()
    result = run_calibration((angle, winch), seed)
    _check(result, angle, winch)
    over = result.overrides()
    assert set(over) == {"angle_sensor", "winch", "vertical"} and set(over["angle_sensor"]) == {"x", "y"}
    # the accelerometer's reading still, over g: its axial gain, less its zero's share of 1 g
    accel = scmod.AccelerometerSection()
    expected = accel.gain_z - accel.bias_mps2 / 9.80665
    assert over["vertical"]["accel_axial_gain"] == pytest.approx(expected, abs=0.003)


def test_an_accelerometer_reading_far_from_1_g_still_is_a_problem():
    angle, winch = scmod.AngleSensorSection(), scmod.WinchSensorSection()
    bad = scmod.AccelerometerSection(gain_z=1.19, bias_mps2=-1.5)  # 1.34 g: broken, or not on the cable
    result = run_calibration((angle, winch, bad), 1)
    assert any("accelerometer" in p for p in result.problems)


@settings(max_examples=4, derandomize=True, deadline=None)
@given(off1=st.floats(-0.05, 0.05), off2=st.floats(-0.05, 0.05), g1=st.floats(0.9, 1.1), g2=st.floats(0.9, 1.1),
       length_off=st.floats(-0.02, 0.02))
def test_the_core_recovers_any_offset_and_gain(off1, off2, g1, g2, length_off):
    angle = scmod.AngleSensorSection(hall_offset1_rad=off1, hall_offset2_rad=off2, hall_gain1=g1, hall_gain2=g2)
    winch = scmod.WinchSensorSection(hall_offset_m=length_off)
    _check(run_calibration((angle, winch), 5), angle, winch)


def _frame(enc1=0.0, enc2=0.0, hall1=0.0, hall2=0.0):
    return CableAngle(enc1, enc2, hall1, hall2)


def test_a_moving_payload_starts_the_still_phase_again_and_says_why():
    cal = Calibrator(CalibrationSettings(still_s=1.0, swing_s=1.0))
    n = round(0.8 / PERIOD_S)
    for _ in range(n):
        cal.add(_frame(), WinchSensor(0.0, 1.2))
    for k in range(n):  # the y encoder creeps by 1 deg
        cal.add(_frame(enc2=k / n * DEG), WinchSensor(0.0, 1.2))
    assert cal.phase == "still" and cal.restarts >= 1
    assert any("moved" in e and " y " in e and "starts again" in e for e in cal.events), cal.events
    for _ in range(round(1.2 / PERIOD_S)):  # still again: the phase ends
        cal.add(_frame(enc2=DEG), WinchSensor(0.0, 1.2))
    assert cal.phase == "swing"


def test_too_little_swing_names_the_axis():
    result = run_calibration(scmod.AngleSensorSection(), 2, swing_deg=(4.0, 1.0))
    assert not result.ok
    assert any(p.startswith("y: swung") and "swing the payload more in y" in p for p in result.problems), result.problems
    assert not any(p.startswith("x") for p in result.problems)


def test_a_bad_hall_is_refused():
    noisy = scmod.AngleSensorSection(hall_noise_deg=3.0)  # ten times the datasheet's
    result = run_calibration((noisy, scmod.WinchSensorSection()), 3)
    assert any("residual" in p and "bad" in p for p in result.problems), result.problems
    # a gain beyond the configuration's range, synthetic: the Hall moves twice as much as the cable
    cal = Calibrator(CalibrationSettings(still_s=0.2, swing_s=2.0))
    while cal.phase == "still":
        cal.add(_frame())
    k = 0
    while cal.phase == "swing":
        th = 3 * DEG * math.sin(2 * math.pi * 0.5 * k * PERIOD_S)
        cal.add(_frame(th, th, 2.0 * th, th))
        k += 1
    assert [p for p in cal.result.problems if p.startswith("x: Hall gain 2.000 outside")], cal.result.problems
    assert cal.result.axes[1].hall_gain == pytest.approx(1.0)


# -- the command ----------------------------------------------------------------------------

SITE = """# crane 3, bay 2: commissioned 2024
[bus]
channel = "can1"  # the second port

[angle_sensor]
angle_limit_deg = 25.0  # the site's own limit

[angle_sensor.x]
hall_gain = 1.3  # a guess, before commissioning

[mass]
rating_kg = 40.0
"""


def _calibrate_on_a_bus(tmp_path, channel: str, *extra: str, tape: bool = True):
    """crane-calibrate against the simulator on a virtual bus (in lockstep), as a site runs it."""
    site = tmp_path / "site.toml"
    if not site.exists():
        site.write_text(SITE)
    scn = commissioning_scenario(scmod.AngleSensorSection(), scmod.WinchSensorSection(), 4, still_s=2.0, swing_s=4.0)
    sim, port, stop = Simulator(scn), open_bus(BusConfig("virtual", channel)), []
    t = threading.Thread(target=sim_run, args=(sim, port, "lockstep", scn.run.duration_s + 5, TruthWriter(None), None,
                                               2.0, lambda: bool(stop)))
    t.start()
    try:
        argv = ["--config", str(site), "--interface", "virtual", "--channel", channel, "--lockstep",
                "--still-s", "2", "--swing-s", "4", *extra]
        if tape:
            argv += ["--cable-length-m", str(scn.payload.cable_length_m)]
        rc = calibrate_cli.main(argv)
    finally:
        stop.append(1)
        t.join()
        port.close()
    return rc, site


def test_the_command_writes_what_it_measured_and_keeps_the_rest(tmp_path, capsys):
    rc, site = _calibrate_on_a_bus(tmp_path, "cal-write")
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "Hall offset" in out and "Hall length offset +" in out and "wrote" in out
    text = site.read_text()
    for kept in ("# crane 3, bay 2: commissioned 2024", 'channel = "can1"  # the second port',
                 "angle_limit_deg = 25.0  # the site's own limit", "rating_kg = 40.0"):
        assert kept in text
    cfg = cfgmod.load(site)
    a, truth = cfg.angle_sensor, scmod.AngleSensorSection()
    assert abs(a.x.hall_offset_rad - truth.hall_offset1_rad) < 2 * OFFSET_BOUND
    assert abs(a.y.hall_offset_rad - truth.hall_offset2_rad) < 2 * OFFSET_BOUND
    assert abs(a.x.hall_gain - truth.hall_gain1) < 0.02 and abs(a.y.hall_gain - truth.hall_gain2) < 0.02
    assert abs(cfg.winch.hall_offset_m - scmod.WinchSensorSection().hall_offset_m) < 2 * LENGTH_BOUND
    assert cfg.angle_sensor.angle_limit_deg == 25.0 and cfg.bus.channel == "can1" and cfg.mass.rating_kg == 40.0
    assert text.count("hall_gain") == 2 and text.count("[angle_sensor.x]") == 1
    # a second commissioning without a tape: new angles, the length offset left as it was
    before = cfg.winch.hall_offset_m
    rc, site = _calibrate_on_a_bus(tmp_path, "cal-again", tape=False)
    out = capsys.readouterr().out
    assert rc == 0 and "left as it is" in out
    again = site.read_text()
    assert again.count("hall_gain") == 2 and again.count("hall_offset_m") == 1
    assert cfgmod.load(site).winch.hall_offset_m == before


def test_a_dry_run_writes_nothing(tmp_path, capsys):
    rc, site = _calibrate_on_a_bus(tmp_path, "cal-dry", "--dry-run")
    assert rc == 0 and "dry run" in capsys.readouterr().out
    assert site.read_text() == SITE


def test_updated_toml_makes_missing_tables_and_loads():
    text = calibrate_cli.updated_toml("# nothing yet\n", {"angle_sensor": {"x": {"hall_gain": 1.01},
                                                                           "y": {"hall_gain": 0.99}},
                                                          "winch": {"hall_offset_m": 0.002}})
    assert text.startswith("# nothing yet\n")
    cfg = cfgmod.from_dict(__import__("tomllib").loads(text))
    assert cfg.angle_sensor.x.hall_gain == 1.01 and cfg.winch.hall_offset_m == 0.002


@pytest.mark.parametrize("argv, says", [
    ([], "--config"),
    (["--config", "SITE", "--cable-length-m", "nan"], "--cable-length-m"),
    (["--config", "SITE", "--cable-length-m", "-1"], "--cable-length-m"),
    (["--config", "SITE", "--cable-length-m", "50"], "outside the plausible cable"),
    (["--config", "SITE", "--still-s", "0"], "--still-s"),
    (["--config", "SITE", "--interface", "socketcand"], "--interface"),
    (["--config", "/nonexistent-dir/site.toml"], "/nonexistent-dir/site.toml"),
    (["--config", "SITE", "--interface", "socketcan", "--channel", "nosuchcan9"], "socketcan"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, says):
    site = tmp_path / "site.toml"
    site.write_text(SITE)
    argv = [str(site) if a == "SITE" else a for a in argv]
    try:
        rc = calibrate_cli.main(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and says in err[0] and err[0].startswith("crane-calibrate: "), err


def test_bad_input_from_the_console_entry_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "firmware.calibrate_cli", "--config", str(tmp_path / "none.toml"),
                           "--interface", "virtual"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr


# -- the firmware with the calibration applied -------------------------------------------

@pytest.mark.parametrize("seed", [1, 3])
def test_calibrated_the_fused_angle_and_the_length_are_right_at_rest(seed):
    errors = {}
    for calibrated in (True, False):
        ls = Lockstep(scenario("rest", 1.35, 3.0, seed), config(calibrated=calibrated))
        rec = ls.run(3.0)
        t = np.array([r["t_s"] for r in rec.truth])
        after = t >= 1.0
        angle = [np.mean([s[f"theta{k}_rad"] - r[f"theta{k}_rad"] for s, r, a in zip(rec.signals, rec.truth, after) if a])
                 for k in (1, 2)]
        est = ls.outputs.snapshot[0]
        length = est.cable_length_m - (ls.sim.truth()["length_m"] - ls.sim.sc.payload.cm_offset_m)
        errors[calibrated] = (max(abs(a) for a in angle) / DEG, abs(length))
        assert not [e for e in rec.events if "fault" in e[1]]
    assert errors[True][0] < 0.05, errors          # the Hall offset no longer passes to the encoder
    assert errors[False][0] > 0.15, errors         # the datasheet's 0.23 deg did
    assert errors[True][1] < 0.5e-3 < 1.5e-3 < errors[False][1], errors  # the Hall length's 2 mm


def test_the_length_offset_is_taken_off_every_hall_length():
    inp = CycleInputs(0, winch=WinchSensor(0.25, 1.252))
    assert hall_length_calibrated(inp, 0.002).winch == WinchSensor(0.25, 1.25)
    assert hall_length_calibrated(inp, 0.0) is inp
    assert hall_length_calibrated(CycleInputs(0), 0.002).winch is None
