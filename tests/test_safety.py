"""Every fault triggers its reaction; a reset works only once the cause is gone;
nothing moves without the dead-man; nothing non-finite reaches a command."""
import dataclasses
import math

import pytest
from simplant import Harness

from drivers.frames import CW_ENABLE_OPERATION, CW_SHUTDOWN, FirmwareMode, ModeRequest, StatusWord
from firmware.safety import Fault

DEG = math.pi / 180
DT = 0.002


def drop(name, field):
    def tamper(inp):
        return dataclasses.replace(inp, **{field: None}, fresh=inp.fresh - {name})
    return tamper


def change(field, **values):
    def tamper(inp):
        return dataclasses.replace(inp, **{field: dataclasses.replace(getattr(inp, field), **values)})
    return tamper


def shift(field, **offsets):
    def tamper(inp):
        frame = getattr(inp, field)
        return dataclasses.replace(inp, **{field: dataclasses.replace(
            frame, **{k: getattr(frame, k) + v for k, v in offsets.items()})})
    return tamper


STOP_CASES = {
    "ANGLE_SENSOR_TIMEOUT": drop("CABLE_ANGLE", "cable_angle"),
    "WINCH_SENSOR_TIMEOUT": drop("WINCH_SENSOR", "winch"),
    "LOAD_CELL_TIMEOUT": drop("LOAD_CELL", "load_cell"),
    "ACCELEROMETER_TIMEOUT": drop("ACCELEROMETER", "accelerometer"),
    "DRIVE_X_TIMEOUT": drop("DRIVE_X_STATUS", "drive_x"),
    "DRIVE_Y_TIMEOUT": drop("DRIVE_Y_STATUS", "drive_y"),
    "DRIVE_Z_TIMEOUT": drop("DRIVE_Z_STATUS", "drive_z"),
    "E2E_ERRORS": lambda inp: dataclasses.replace(inp, e2e_errors=1),
    "ENCODER_HALL_DISAGREEMENT": shift("cable_angle", theta1_hall_rad=5 * DEG),
    "CABLE_ANGLE_LIMIT": shift("cable_angle", theta2_enc_rad=35 * DEG, theta2_hall_rad=35 * DEG),
    "SLACK_CABLE": change("load_cell", tension_N=5.0),
    "DRIVE_FAULT": change("drive_y", status_word=int(StatusWord.FAULT)),
    "LOOP_OVERRUNS": lambda inp: dataclasses.replace(inp, overruns_in_row=5),
    "WALL_BREACH": change("drive_x", position_m=3.4),
    "IMPLAUSIBLE_VALUE": shift("winch", cable_enc_m=2.65, cable_hall_m=2.65),
    "WINCH_DISAGREEMENT": shift("winch", cable_hall_m=0.2),
}


def moving_harness():
    h = Harness(length_m=1.25)
    h.start(ModeRequest.COOPERATION)
    h.displace((4 * DEG, -3 * DEG))  # the operator pushes
    h.run(250)
    cmd = h.history[-1][2]
    assert abs(cmd[0]) > 0.01 and abs(cmd[1]) > 0.01, cmd  # really moving
    return h


def pulse_reset(h, rehome=True):
    """Press and release the fault-reset button; then (``rehome``) wait for the
    homing a reset starts."""
    h.plant.fault_reset = True
    h.run(30)
    h.plant.fault_reset = False
    h.run(30)
    if rehome and h.mode == FirmwareMode.STARTUP:
        h.run(round(h.config.angle_sensor.homing_time_s / DT) + 20)
        for _ in range(40):  # (homing waits for the cable to be still: a swing left by the stop)
            if h.mode != FirmwareMode.STARTUP:
                break
            h.run(50)


def _check_controlled_stop(h, start, limit):
    """From the period the fault stops the crane, the commands change by at most ``limit``
    (m/s^2); before it (the few periods the fault takes to be seen) by at most the mode's
    own acceleration limit: cooperation may be braking a stop of its own at a_max."""
    rows = h.history[start:]
    stop = next(k for k, (m, _, _, _) in enumerate(rows) if m == FirmwareMode.CONTROLLED_STOP)
    cmds = [c for _, _, c, _ in rows]
    a_max = h.config.limits.acceleration_max_mps2
    for k, (prev, cur) in enumerate(zip(cmds, cmds[1:])):
        bound = limit if k + 1 >= stop else a_max
        for axis in range(3):
            assert abs(cur[axis] - prev[axis]) <= bound * DT + 1e-9, (k + 1 - stop, axis)
    assert cmds[-1] == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("fault", STOP_CASES)
def test_stop_fault_gives_controlled_stop_then_drives_disabled(fault):
    h = moving_harness()
    bit = int(Fault[fault])
    start = len(h.history) - 1
    h.tamper = STOP_CASES[fault]
    h.run(2000)
    modes = [m for m, _, _, _ in h.history[start:]]
    assert h.state.faults & bit, f"{fault} not latched: {Fault(h.state.faults)!r}"
    assert FirmwareMode.CONTROLLED_STOP in modes
    assert h.mode == FirmwareMode.FAULT
    assert h.outputs.commands[0].control_word == int(CW_SHUTDOWN)
    # (beyond the wall, the stop brakes harder: the wall curve, up to the acceleration limit)
    _check_controlled_stop(h, start, h.config.limits.acceleration_max_mps2 if fault == "WALL_BREACH"
                           else h.config.safety.stop_deceleration_mps2)
    # reset while the cause is still there: nothing clears, at any period from the press on
    pressed = len(h.history)
    pulse_reset(h)
    # (a drive in FAULT holds the press for [drives] fault_reset_timeout_s: past it, it has lapsed)
    h.run(round(h.config.drives.fault_reset_timeout_s / DT))
    assert all(m == FirmwareMode.FAULT and f & bit for m, f, _, _ in h.history[pressed:]), \
        next((k, m.name, Fault(f)) for k, (m, f, _, _) in enumerate(h.history[pressed:])
             if m != FirmwareMode.FAULT or not f & bit)
    # cause gone: the reset clears it and the crane is ready again
    h.tamper = None
    h.plant.mode_request = ModeRequest.NONE
    h.run(1500)  # let leaky counters drain and sources come back
    pulse_reset(h, rehome=False)
    assert not h.state.faults & bit, Fault(h.state.faults)
    # the reset homes the angle and the cable length again, drives disabled meanwhile
    assert h.mode == FirmwareMode.STARTUP and not h.state.winch.homed
    assert h.outputs.commands[0].control_word == int(CW_SHUTDOWN)
    # (homing waits for a still cable: the stop left a swing of about 3 deg, undamped with the
    # drives off, and whether a 0.5 s window of it moves less than 2 deg on both axes is its phase)
    h.run(round(h.config.angle_sensor.homing_time_s / DT) + 20)
    for _ in range(40):
        if h.mode != FirmwareMode.STARTUP:
            break
        assert h.outputs.commands[0].control_word == int(CW_SHUTDOWN)
        h.run(50)
    assert h.mode == FirmwareMode.IDLE


def test_pendant_timeout_stops_and_latches():
    h = moving_harness()
    h.tamper = drop("PENDANT", "pendant")
    h.run(600)
    assert h.state.faults & Fault.PENDANT_TIMEOUT and h.mode == FirmwareMode.FAULT
    h.tamper = None
    pulse_reset(h)
    # the mode button is still held: the crane does not resume by itself
    assert h.mode == FirmwareMode.IDLE and h.state.faults == 0
    h.run(200)
    assert h.mode == FirmwareMode.IDLE


def test_faults_latch_after_their_cause_goes():
    h = moving_harness()
    h.tamper = STOP_CASES["WALL_BREACH"]
    h.run(5)
    h.tamper = None
    h.run(1500)
    assert h.state.faults & Fault.WALL_BREACH and h.mode == FirmwareMode.FAULT


def test_overload_inhibits_lifting_only():
    h = Harness(length_m=1.25, mass_kg=60.0)
    h.start(ModeRequest.COOPERATION)
    h.run(500)
    assert h.state.faults & Fault.OVERLOAD
    assert h.mode == FirmwareMode.COOPERATION
    assert h.outputs.status.lift_inhibited == 1
    # the operator asks to float and pulls up: the winch never shortens the cable
    h.plant.float_request = True
    h.tamper = shift("load_cell", tension_N=-100.0)
    h.run(500)
    assert all(c[2] >= 0.0 for _, _, c, _ in h.history[-500:])


def test_homing_fails_when_the_cable_never_keeps_still():
    h = Harness()
    h.tamper = lambda inp: dataclasses.replace(inp, cable_angle=dataclasses.replace(
        inp.cable_angle, theta1_enc_rad=(3 * DEG if (inp.cycle // 20) % 2 else -3 * DEG)))
    h.run(2500)
    assert h.state.faults & Fault.HOMING_FAILED and h.mode == FirmwareMode.FAULT
    pulse_reset(h)
    assert h.mode == FirmwareMode.FAULT


def test_nothing_moves_without_the_deadman():
    """The request pressed once the crane is ready (held from power-up, only the edge
    detector would be seen), the dead-man released: idle and 0 at every period, no
    drive enabled; the same press with the dead-man starts cooperation."""
    h = Harness()
    h.plant.deadman = False
    h.plant.theta[0] = 5 * DEG
    assert h.run(1500, until=lambda hh: hh.mode == FirmwareMode.IDLE)
    start = len(h.history)
    h.plant.mode_request = ModeRequest.COOPERATION
    words = []
    for _ in range(1000):
        h.run(1)
        words += [c.control_word for c in h.outputs.commands]
    assert all(m == FirmwareMode.IDLE for m, _, _, _ in h.history[start:])
    assert all(c == (0.0, 0.0, 0.0) for _, _, c, _ in h.history)
    assert int(CW_ENABLE_OPERATION) not in words
    h.plant.mode_request = ModeRequest.NONE
    h.plant.deadman = True
    h.run(5)
    h.plant.mode_request = ModeRequest.COOPERATION
    assert h.run(600, until=lambda hh: hh.mode == FirmwareMode.COOPERATION)


def test_releasing_the_deadman_stops_without_a_fault():
    h = moving_harness()
    start = len(h.history) - 1
    h.plant.deadman = False
    h.run(1000)
    assert h.mode == FirmwareMode.IDLE and h.state.faults == 0
    _check_controlled_stop(h, start, h.config.safety.stop_deceleration_mps2)


@pytest.mark.parametrize("field,value", [("theta1_enc_rad", math.nan), ("theta2_hall_rad", math.inf)])
def test_non_finite_input_never_reaches_a_command(field, value):
    h = moving_harness()
    h.tamper = change("cable_angle", **{field: value})
    h.run(400)
    for _, _, cmd, _ in h.history:
        assert all(math.isfinite(c) for c in cmd)
    assert h.state.faults & Fault.IMPLAUSIBLE_VALUE
    assert h.mode in (FirmwareMode.CONTROLLED_STOP, FirmwareMode.FAULT)


def test_transitions_and_faults_are_reported_as_events():
    h = Harness()
    events = []
    for _ in range(400):
        h.run(1)
        events += h.outputs.events
    assert "mode: STARTUP -> IDLE" in events
    h.tamper = STOP_CASES["WALL_BREACH"]
    for _ in range(1000):
        h.run(1)
        events += h.outputs.events
    # (the jump of the position is also implausible against the drive's velocity)
    assert any(e.startswith("fault: wall_breach") for e in events) and "mode: IDLE -> FAULT" in events


def test_shutdown_stops_under_control_then_disables_the_drives():
    h = moving_harness()
    start = len(h.history) - 1
    h.tamper = lambda inp: dataclasses.replace(inp, shutdown=True)
    h.run(1000)
    assert h.mode == FirmwareMode.IDLE and h.state.faults == 0
    _check_controlled_stop(h, start, h.config.safety.stop_deceleration_mps2)
    assert h.outputs.commands[0].control_word == int(CW_SHUTDOWN)


def test_a_drive_that_disables_itself_is_a_drive_fault():
    """Its watchdog tripped (the firmware stalled), or it quick-stopped on its own."""
    h = moving_harness()
    h.tamper = change("drive_z", status_word=int(StatusWord.SWITCH_ON_DISABLED | StatusWord.VOLTAGE_ENABLED))
    n = h.config.safety.drive_enable_cycles
    h.run(n)
    assert not h.state.faults & Fault.DRIVE_FAULT  # not at once: enabling takes a moment
    h.run(1)
    assert h.state.faults & Fault.DRIVE_FAULT, f"no drive fault {n + 1} periods off"
    h.run(600)
    assert h.mode == FirmwareMode.FAULT


@pytest.mark.parametrize("source", ["CABLE_ANGLE", "DRIVE_X_STATUS", "LOAD_CELL"])
def test_a_node_silent_for_a_moment_during_start_up_delays_it_and_one_that_stays_silent_is_a_fault(source):
    """Start-up, drives disabled: a node still booting, or one that answered and then
    stalled for a moment (a process starting on a loaded machine), delays start-up; one
    that has not settled by the end of the start-up grace is its timeout fault."""
    from firmware.supervision import STARTUP_GRACE_S

    field = {"CABLE_ANGLE": "cable_angle", "DRIVE_X_STATUS": "drive_x", "LOAD_CELL": "load_cell"}[source]
    fault = {"CABLE_ANGLE": Fault.ANGLE_SENSOR_TIMEOUT, "DRIVE_X_STATUS": Fault.DRIVE_X_TIMEOUT,
             "LOAD_CELL": Fault.LOAD_CELL_TIMEOUT}[source]
    grace = round(STARTUP_GRACE_S / DT)
    h = Harness(length_m=1.25)
    h.run(20)  # every node answered
    h.tamper = drop(source, field)
    h.run(100)  # then this one is silent for 0.2 s (ten times its timeout)
    assert h.mode == FirmwareMode.STARTUP and not h.state.faults
    h.tamper = None
    assert h.run(grace, until=lambda hh: hh.mode == FirmwareMode.IDLE)
    assert not h.state.faults
    # silent until the grace is over: its fault, and start-up is over
    h = Harness(length_m=1.25)
    h.tamper = drop(source, field)
    h.run(grace - 2)
    assert h.mode == FirmwareMode.STARTUP and not h.state.faults
    h.run(3)
    assert h.state.faults & fault and h.mode == FirmwareMode.FAULT
    assert all(cmd == (0.0, 0.0, 0.0) for _, _, cmd, _ in h.history)


def test_the_plain_fault_bits_are_the_fault_flags():
    """safety.F (plain ints for the cycle) is built at import: built again, every bit is
    its Fault's (make mutants: an import-time builder is seen by no other test)."""
    from firmware.safety import _Bits

    bits = _Bits()
    assert {f.name: getattr(bits, f.name) for f in Fault} == {f.name: int(f) for f in Fault}
    assert all(type(getattr(bits, f.name)) is int for f in Fault)


def test_faults_are_described_by_name_in_bit_order_and_none_is_said():
    from firmware.safety import describe
    assert describe(0) == "none"
    assert describe(Fault.OVERLOAD) == "overload"
    assert describe(Fault.SLACK_CABLE | Fault.ANGLE_SENSOR_TIMEOUT) == "angle_sensor_timeout, slack_cable"
