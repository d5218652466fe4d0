"""The supervision phase's decisions one at a time (firmware/supervision.py), pure: the
state from ``initial_state``, the inputs as a ``CycleInputs`` with every source present
unless a test takes one away. Each test pins a decision that ``make mutants`` found
unpinned by the fast tests: a fault that wipes out the others of its period, the slow
E2E bucket, a foreign sender, a drive behind a silent one."""
import dataclasses
from types import SimpleNamespace

import pytest

from drivers.frames import DriveStatus, FirmwareMode, StatusWord
from firmware.config import Config
from firmware.cycle import initial_state
from firmware.inputs import SOURCES, CycleInputs
from firmware.safety import F
from firmware.supervision import FAULT_RESET_ON_PERIODS, FAULT_RESET_TRAIN, drive_faults, source_faults

CONFIG = Config()
RUNNING = int(StatusWord.OPERATION_ENABLED | StatusWord.SWITCHED_ON | StatusWord.READY_TO_SWITCH_ON
              | StatusWord.VOLTAGE_ENABLED | StatusWord.QUICK_STOP_N)


def _state(mode=FirmwareMode.COOPERATION):
    s = initial_state(CONFIG)
    s.mode = mode
    return s


def _present(**changes) -> CycleInputs:
    """Every source heard this period (source_faults asks only whether each is there)."""
    drive = DriveStatus(RUNNING, 1.0, 0.0)
    values = {src.field: object() for src in SOURCES}
    values.update(drive_x=drive, drive_y=drive, drive_z=drive)
    values.update(changes)
    return CycleInputs(0, **values)


# -- source_faults ---------------------------------------------------------------------------
def test_every_source_present_is_no_fault_and_each_one_missing_is_its_own():
    s = _state()
    assert source_faults(s, _present()) == 0
    for src in SOURCES:
        assert source_faults(_state(), _present(**{src.field: None})) == src.fault, src.frame


def test_two_sources_missing_in_one_period_are_both_faults():
    a, b = SOURCES[0], SOURCES[-1]
    assert source_faults(_state(), _present(**{a.field: None, b.field: None})) == a.fault | b.fault


def test_e2e_errors_and_a_foreign_sender_keep_the_timeouts_of_their_period():
    limit = CONFIG.safety.e2e_error_limit
    a = SOURCES[1]
    assert source_faults(_state(), _present(**{a.field: None}, e2e_errors=limit)) == a.fault | F.E2E_ERRORS
    assert source_faults(_state(), _present(**{a.field: None}, foreign_frames=1)) == a.fault | F.FOREIGN_SENDER
    assert source_faults(_state(), _present(e2e_errors=limit, foreign_frames=1)) == F.E2E_ERRORS | F.FOREIGN_SENDER


def test_a_frame_with_the_firmwares_own_identifier_from_another_sender_is_a_fault():
    assert source_faults(_state(), _present(foreign_frames=1)) == F.FOREIGN_SENDER
    assert source_faults(_state(), _present(foreign_frames=0)) == 0


def test_a_persistent_low_error_rate_trips_the_slow_bucket_at_its_limit():
    """One error every e2e_leak_cycles + 50 periods: the fast bucket forgets each before
    the next, the slow one keeps them (it forgets one per e2e_slow_leak_cycles clean
    periods) and trips at its e2e_slow_error_limit-th error, not one before."""
    saf = CONFIG.safety
    gap = saf.e2e_leak_cycles + 50
    assert gap < saf.e2e_slow_leak_cycles
    s = _state()
    errors = 0
    tripped_at = None
    for k in range(gap * (saf.e2e_slow_error_limit + 2)):
        e = 1 if k % gap == 0 else 0
        errors += e
        if source_faults(s, _present(e2e_errors=e)) & F.E2E_ERRORS and tripped_at is None:
            tripped_at = errors
        assert s.e2e_bucket.level <= 1  # the fast bucket alone never would
    assert tripped_at == saf.e2e_slow_error_limit


# -- drive_faults ----------------------------------------------------------------------------
@pytest.mark.parametrize("axis", "XYZ")
def test_a_latched_drive_fault_of_a_drive_gone_silent_is_not_taken_as_gone(axis):
    """Its status missing and its timeout latched: the drive fault stays (it may be in FAULT);
    with no timeout latched (a drive not seen yet, or one frame late) or no drive fault
    latched, a missing status is no drive fault."""
    inp = _present(**{f"drive_{axis.lower()}": None})
    timeout = {"X": F.DRIVE_X_TIMEOUT, "Y": F.DRIVE_Y_TIMEOUT, "Z": F.DRIVE_Z_TIMEOUT}[axis]
    s = _state(FirmwareMode.FAULT)
    s.faults = F.DRIVE_FAULT | timeout
    assert drive_faults(s, inp, CONFIG) == F.DRIVE_FAULT
    s.faults = F.DRIVE_FAULT
    assert drive_faults(s, inp, CONFIG) == 0
    s.faults = timeout
    assert drive_faults(s, inp, CONFIG) == 0
    s.faults = F.DRIVE_FAULT | timeout
    assert drive_faults(s, _present(), CONFIG) == 0  # (its status back and not in FAULT: gone)


@pytest.mark.parametrize("silent", ["drive_x", "drive_y"])
def test_a_drive_in_fault_behind_a_silent_drive_is_still_a_drive_fault(silent):
    """The drive before it has sent nothing this period (its timeout is another fault):
    the drives after it are still looked at."""
    faulted = DriveStatus(RUNNING | int(StatusWord.FAULT), 1.0, 0.0)
    inp = _present(**{silent: None, "drive_z": faulted})
    assert drive_faults(_state(), inp, CONFIG) == F.DRIVE_FAULT
    assert drive_faults(_state(), dataclasses.replace(inp, drive_z=DriveStatus(RUNNING, 1.0, 0.0)), CONFIG) == 0


# -- motion_faults ---------------------------------------------------------------------------
def _motion(s, angle_ready=True, **changes):
    from firmware.supervision import motion_faults
    return motion_faults(s, _present(**changes), SimpleNamespace(angle_ready=angle_ready), CONFIG)


def _homing_limit():
    """The periods start-up may home for: the grace, then homing_time_s per attempt."""
    from drivers.dbc import PERIOD_S
    from firmware.supervision import HOMING_ATTEMPTS, STARTUP_GRACE_S
    return round((CONFIG.angle_sensor.homing_time_s * HOMING_ATTEMPTS + STARTUP_GRACE_S) / PERIOD_S)


@pytest.mark.parametrize("axis", [0, 1])
def test_a_cart_past_its_workspace_by_more_than_wall_breach_m_is_a_fault_at_it_not(axis):
    """[safety] wall_breach_m beyond either end of the workspace is tolerated (the drive's
    own overshoot); a micrometre more is WALL_BREACH, on either axis and either end."""
    s = _state()
    ax = s.carts[axis]
    b = CONFIG.safety.wall_breach_m
    for position, fault in ((-b, 0), (-b - 1e-6, F.WALL_BREACH), (ax.workspace_m + b, 0),
                            (ax.workspace_m + b + 1e-6, F.WALL_BREACH)):
        drive = DriveStatus(RUNNING, position, 0.0)
        assert _motion(s, **{ax.drive_field: drive}) == fault, (ax.drive_field, position)


def test_overruns_in_a_row_are_a_fault_at_the_configured_limit_not_one_before():
    n = CONFIG.safety.overrun_limit
    assert _motion(_state(), overruns_in_row=n - 1) == 0
    assert _motion(_state(), overruns_in_row=n) == F.LOOP_OVERRUNS
    assert _motion(_state(), overruns_in_row=n, drive_x=DriveStatus(RUNNING, -1.0, 0.0)) \
        == F.LOOP_OVERRUNS | F.WALL_BREACH


@pytest.mark.parametrize("angle_ready, winch_homed", [(True, True), (False, True), (True, False)])
def test_homing_that_never_succeeds_is_a_fault_one_period_past_its_time_and_a_homed_crane_never(
        angle_ready, winch_homed):
    """Start-up may home for [angle_sensor] homing_time_s x HOMING_ATTEMPTS after the
    grace; one period more without the angle and the cable length both homed is
    HOMING_FAILED, which lasts until homing succeeds. Homed, start-up is never it."""
    limit = _homing_limit()
    homed = angle_ready and winch_homed
    s = _state(FirmwareMode.STARTUP)
    s.winch.length.offset_m = 0.0 if winch_homed else None  # the cable length homed or not
    s.cycles_in_mode = limit
    assert _motion(s, angle_ready) == 0
    s.cycles_in_mode = limit + 1
    assert _motion(s, angle_ready) == (0 if homed else F.HOMING_FAILED)
    s.mode, s.faults = FirmwareMode.FAULT, F.HOMING_FAILED  # latched: its cause lasts until homed
    assert _motion(s, angle_ready) == (0 if homed else F.HOMING_FAILED)


def test_homing_failed_keeps_the_other_faults_of_its_period():
    n = CONFIG.safety.overrun_limit
    s = _state(FirmwareMode.STARTUP)
    s.cycles_in_mode = _homing_limit() + 1
    assert _motion(s, False, overruns_in_row=n) == F.HOMING_FAILED | F.LOOP_OVERRUNS
    s.mode, s.faults = FirmwareMode.FAULT, F.HOMING_FAILED
    assert _motion(s, False, overruns_in_row=n) == F.HOMING_FAILED | F.LOOP_OVERRUNS


# -- payload_faults --------------------------------------------------------------------------
FL = CONFIG.float
MID = 0.5 * (FL.min_length_m + FL.max_length_m)
CHANGE_N = CONFIG.mass.payload_change_N


def _float_state():
    s = _state(FirmwareMode.FLOAT_ONLY)
    s.float_active = True
    s.mass.updates, s.mass.mass_kg = 500, 30.0
    return s


def _payload(s, force_N, length_m=1.25, at_wall=False, relearned=False):
    from firmware.supervision import payload_faults
    s.winch.float_ctl.at_wall = at_wall
    est = SimpleNamespace(cable_length_m=length_m, operator_force_N=force_N, mass_relearned=relearned,
                          mass_instant_kg=31.5)
    return payload_faults(s, est, CONFIG)


@pytest.mark.parametrize("sign", [1, -1])
def test_in_float_a_force_past_payload_change_n_for_its_time_is_a_payload_change(sign):
    """[mass] payload_change_N exceeded for payload_change_time_s in float: PAYLOAD_CHANGE
    (lifting held) in that period, not one before, the mass estimated again, said; the
    hold lasts after the force has gone."""
    n = round(CONFIG.mass.payload_change_time_s / 0.002)
    s = _float_state()
    for _ in range(n - 1):
        assert _payload(s, sign * (CHANGE_N + 0.5)) == (0, [])
    fault, events = _payload(s, sign * (CHANGE_N + 0.5))
    assert fault == F.PAYLOAD_CHANGE and s.mass_watch.hold and s.mass.updates == 0
    assert events == [f"payload change in float ({sign * (CHANGE_N + 0.5):+.0f} N): lifting held, "
                      "the mass is estimated again"]
    assert _payload(s, 0.0) == (F.PAYLOAD_CHANGE, [])


def test_at_payload_change_n_or_out_of_float_the_force_is_a_person():
    n = round(CONFIG.mass.payload_change_time_s / 0.002)
    s = _float_state()
    for _ in range(3 * n):
        assert _payload(s, CHANGE_N) == (0, [])
    s = _float_state()
    s.float_active = False
    for _ in range(3 * n):
        assert _payload(s, 3 * CHANGE_N) == (0, [])
    assert s.mass.updates == 500


@pytest.mark.parametrize("length_m, changes", [(FL.max_length_m, True), (MID + 1e-6, True), (MID, False),
                                               (FL.min_length_m, False)])
def test_at_an_end_of_the_range_only_a_downward_force_at_the_bottom_is_a_change_after_the_wall_time(
        length_m, changes):
    """At an end of the vertical range (the admittance at its wall) a person may press on:
    at the bottom half (the cable longer than mid-range) a downward force past
    payload_change_N for payload_change_wall_time_s is a part added; at the top none is,
    nor an upward force anywhere."""
    n = round(CONFIG.mass.payload_change_wall_time_s / 0.002)
    s = _float_state()
    for _ in range(n + 5):
        assert _payload(s, CHANGE_N + 5.0, length_m, at_wall=True)[0] == 0  # upward: never
    results = [_payload(s, -(CHANGE_N + 5.0), length_m, at_wall=True)[0] for _ in range(n)]
    assert results[:-1] == [0] * (n - 1)
    assert results[-1] == (F.PAYLOAD_CHANGE if changes else 0)


def test_a_change_found_before_float_and_a_relearned_mass_are_said_once():
    s = _float_state()
    s.mass_watch.changed_at_start = True
    assert _payload(s, 0.0) == (0, ["payload change before float: float refused, lifting held, the mass is "
                                    "estimated again"])
    assert _payload(s, 0.0) == (0, [])
    assert _payload(s, 0.0, relearned=True) == (0, ["payload changed (31.5 kg hang now): the mass is estimated "
                                                    "again"])


# -- supervise: its own decisions, the checks it calls given ------------------------------------
@pytest.fixture
def alone(monkeypatch):
    """supervise with every check it calls answering what the test says (0 unless told)."""
    from firmware import supervision as sup
    said = {"estimator": 0, "plausibility": 0}
    monkeypatch.setattr(sup, "estimator_faults", lambda *a: said["estimator"])
    monkeypatch.setattr(sup, "source_faults", lambda *a: 0)
    monkeypatch.setattr(sup, "drive_faults", lambda *a: 0)
    monkeypatch.setattr(sup, "motion_faults", lambda *a: 0)
    monkeypatch.setattr(sup, "canopen_faults", lambda *a: (0, []))
    monkeypatch.setattr(sup, "payload_faults", lambda *a: (0, []))
    s = _state()
    monkeypatch.setattr(s.plausibility, "check", lambda *a: said["plausibility"])

    def run(periods=1, reset=False, **inputs):
        return sup.supervise(s, CycleInputs(0, periods=periods, **inputs), None, False, reset, CONFIG)
    return s, said, run


def test_a_quiet_period_says_nothing_and_latches_nothing(alone):
    s, _, run = alone
    assert run() == [] and s.faults == 0


def test_a_wake_up_later_than_its_limit_is_a_loop_overrun_and_said_with_its_figures(alone):
    """[safety] late_wakeup_limit_s (30 ms): 15 periods since the last is at the limit
    and nothing; 16 is LOOP_OVERRUNS, said with the periods missed, the gap and the limit."""
    from firmware.safety import describe
    s, _, run = alone
    limit = CONFIG.safety.late_wakeup_limit_s
    at = round(limit / 0.002)
    assert run(periods=at) == [] and s.faults == 0
    events = run(periods=at + 1)
    assert s.faults == F.LOOP_OVERRUNS
    assert events == [f"late wake-up: {at} periods missed ({(at + 1) * 2:g} ms since the last; "
                      f"limit {limit * 1e3:g} ms)", f"fault: {describe(F.LOOP_OVERRUNS)}"]


def test_a_new_fault_is_said_with_the_plausibility_reasons_only_when_it_is_one_of_theirs(alone):
    from firmware.safety import describe
    s, said, run = alone
    s.plausibility.reasons = ["tension against m (g - a): 40 N off", "drive X not following"]
    said["estimator"] = F.ANGLE_SENSOR_TIMEOUT
    assert run() == [f"fault: {describe(F.ANGLE_SENSOR_TIMEOUT)}"]
    assert run() == []  # latched: said once
    said["plausibility"] = F.IMPLAUSIBLE_PHYSICS
    assert run() == [f"fault: {describe(F.IMPLAUSIBLE_PHYSICS)} (tension against m (g - a): 40 N off; "
                     "drive X not following)"]


# -- canopen_faults: what is said of a drive's heartbeat ----------------------------------------
def _heartbeats(s, *states):
    from drivers.frames import Heartbeat
    from firmware.supervision import canopen_faults
    hb = tuple(None if st is None else Heartbeat(st) for st in states) + (None,) * (3 - len(states))
    return canopen_faults(s, CycleInputs(0, drive_heartbeats=hb))


def test_a_drive_first_heard_operational_is_not_said_any_other_first_state_is():
    from drivers.canopen_master import nmt_state_text
    from firmware.supervision import NMT_OPERATIONAL
    s = _state()
    assert _heartbeats(s, NMT_OPERATIONAL) == (0, [])
    assert _heartbeats(s, NMT_OPERATIONAL) == (0, [])
    s = _state()
    assert _heartbeats(s, 127) == (F.DRIVE_FAULT, [f"drive X is in NMT state {nmt_state_text(127)}"])


def test_a_drive_that_leaves_operational_or_boots_is_said_and_a_fault():
    from drivers.canopen_master import nmt_state_text
    from firmware.supervision import NMT_BOOT_UP, NMT_OPERATIONAL
    s = _state()
    _heartbeats(s, NMT_OPERATIONAL, NMT_OPERATIONAL)
    assert _heartbeats(s, NMT_OPERATIONAL, 127) == (F.DRIVE_FAULT, [f"drive Y is in NMT state {nmt_state_text(127)}"])
    assert _heartbeats(s, NMT_BOOT_UP, 127) == (F.DRIVE_FAULT, [
        "drive X booted (it reset): it needs its configuration again (the fault reset gives it); its position "
        "continues from the last one known"])


def test_a_foreign_sender_is_said_once_when_its_fault_is_new(alone, monkeypatch):
    """Frames with the firmware's own identifiers from another node: FOREIGN_SENDER, and
    the words for it once, in the period the fault is new; not again while it is latched,
    and not for another fault while such frames come."""
    from firmware import supervision as sup
    from firmware.safety import describe
    s, said, supervise = alone
    monkeypatch.setattr(sup, "source_faults", lambda s_, inp: F.FOREIGN_SENDER if inp.foreign_frames else 0)

    def run(foreign):
        return supervise(foreign_frames=foreign)
    words = "another node sends frames with the firmware's own identifiers: a forger or a second firmware on the bus"
    assert run(1) == [f"fault: {describe(F.FOREIGN_SENDER)}", words]
    assert run(1) == []
    said["estimator"] = F.LOAD_CELL_TIMEOUT
    assert run(2) == [f"fault: {describe(F.LOAD_CELL_TIMEOUT)}"]
    assert s.faults == F.FOREIGN_SENDER | F.LOAD_CELL_TIMEOUT


def test_a_reset_that_clears_a_fault_says_which(alone):
    from firmware.safety import describe
    s, said, run = alone
    said["estimator"] = F.ANGLE_SENSOR_TIMEOUT | F.LOAD_CELL_TIMEOUT
    run()
    said["estimator"] = F.LOAD_CELL_TIMEOUT  # the angle sensor is back, the load cell not
    assert run(reset=True) == [f"reset: {describe(F.ANGLE_SENSOR_TIMEOUT)}"]
    assert s.faults == F.LOAD_CELL_TIMEOUT


# -- drive_restarts: which heartbeats mean a drive may have reset ---------------------------------
def _restarts(seen, states):
    from drivers.frames import Heartbeat
    from firmware.supervision import drive_restarts
    s = _state()
    s.nmt_states[:] = list(seen)
    rereferenced = []
    s.feedback = tuple(SimpleNamespace(rereference=lambda k=k: rereferenced.append(k)) for k in range(3))
    drive_restarts(s, CycleInputs(0, drive_heartbeats=tuple(None if st is None else Heartbeat(st) for st in states)))
    return [k for k in range(3) if s.drive_restarted[k]], rereferenced


def test_a_boot_up_or_leaving_operational_may_be_a_reset_behind_a_silent_drive_too():
    from firmware.supervision import NMT_BOOT_UP, NMT_OPERATIONAL
    op = NMT_OPERATIONAL
    assert _restarts((op, op, op), (None, NMT_BOOT_UP, None)) == ([1], [1])
    assert _restarts((op, op, op), (None, None, 127)) == ([2], [2])   # left operational: a hidden boot-up
    assert _restarts((op, op, op), (op, op, op)) == ([], [])


def test_back_operational_after_a_lost_heartbeat_or_the_same_state_again_is_no_reset():
    from firmware.supervision import HEARTBEAT_LOST, NMT_OPERATIONAL
    op = NMT_OPERATIONAL
    assert _restarts((HEARTBEAT_LOST, op, op), (op, op, op)) == ([], [])
    assert _restarts((127, op, op), (127, op, op)) == ([], [])
    assert _restarts((HEARTBEAT_LOST, op, op), (127, op, op)) == ([0], [0])  # back in another state: may have


def test_a_late_wake_up_keeps_the_other_faults_of_its_period(alone):
    s, said, run = alone
    said["estimator"] = F.CABLE_ANGLE_LIMIT
    run(periods=round(CONFIG.safety.late_wakeup_limit_s / 0.002) + 1)
    assert s.faults == F.CABLE_ANGLE_LIMIT | F.LOOP_OVERRUNS


@pytest.mark.parametrize("mode, enabled", [(FirmwareMode.COOPERATION, True), (FirmwareMode.CONTROLLED_STOP, True),
                                           (FirmwareMode.IDLE, False), (FirmwareMode.FAULT, False)])
def test_the_plausibility_checks_are_told_whether_the_drives_are_enabled(alone, monkeypatch, mode, enabled):
    """(A drive that does not follow its command is a fault only while it is enabled.)"""
    s, _, run = alone
    s.mode = mode
    told = []
    monkeypatch.setattr(s.plausibility, "check", lambda s_, inp, est, on: told.append(on) or 0)
    run()
    assert told == [enabled]


def test_a_drive_first_heard_booting_may_have_reset_one_first_heard_in_another_state_not():
    from firmware.supervision import NMT_BOOT_UP
    assert _restarts((None, None, None), (NMT_BOOT_UP, None, None)) == ([0], [0])
    assert _restarts((None, None, None), (127, None, None)) == ([], [])


# -- drive_recovery: the fault reset of drives in FAULT ------------------------------------------
def _faulted(*axes):
    status = {a: DriveStatus(RUNNING | (int(StatusWord.FAULT) if a in axes else 0), 1.0, 0.0) for a in "XYZ"}
    return _present(drive_x=status["X"], drive_y=status["Y"], drive_z=status["Z"])


def test_a_fault_reset_of_two_drives_in_fault_applies_once_both_have_left_it_and_says_both():
    from firmware.supervision import drive_recovery
    s = _state(FirmwareMode.FAULT)
    assert drive_recovery(s, _faulted("X", "Y"), True, CONFIG) == (False, [
        "fault reset: drive X, Y told to reset its fault (control word bit 7); the reset applies once it has "
        "left it"])
    assert s.fault_reset_pulse
    assert drive_recovery(s, _faulted("Y"), False, CONFIG) == (False, [])
    assert s.fault_reset_pulse  # (held while Y is in fault: a lost frame loses no edge)
    assert drive_recovery(s, _faulted(), False, CONFIG) == (True, ["drive X, Y left its fault: the fault reset applies"])
    assert s.fault_resetting == () and not s.fault_reset_pulse


def test_the_fault_reset_bit_is_a_train_while_the_drive_is_in_fault_and_never_set_while_enabled():
    """Held high, bit 7 gave a drive whose cause went while the press was held no new edge (CiA
    402 resets on the rising edge): a second press was needed. As a train it has an edge every
    FAULT_RESET_TRAIN periods; in a mode whose drives are enabled it is never set."""
    from firmware.supervision import drive_recovery
    s = _state(FirmwareMode.FAULT)
    drive_recovery(s, _faulted("X"), True, CONFIG)
    bits = [s.fault_reset_pulse]
    for _ in range(3 * FAULT_RESET_TRAIN):
        drive_recovery(s, _faulted("X"), False, CONFIG)
        bits.append(s.fault_reset_pulse)
    edges = [k for k in range(1, len(bits)) if bits[k] and not bits[k - 1]]
    assert edges == [FAULT_RESET_TRAIN, 2 * FAULT_RESET_TRAIN, 3 * FAULT_RESET_TRAIN]
    assert all(bits[k] for k in range(FAULT_RESET_ON_PERIODS))  # (from the press's period on)
    s.mode = FirmwareMode.COOPERATION
    for _ in range(FAULT_RESET_TRAIN):
        drive_recovery(s, _faulted("X"), False, CONFIG)
        assert not s.fault_reset_pulse


def test_a_second_press_during_the_train_restarts_its_time_and_applies_nothing_meanwhile():
    """Pressed again while a drive is still in FAULT: not applied to the other faults (a break
    test: a second press cleared a load cell timeout with drive Y still in FAULT); the train's
    time starts again from it, and the one press applies once the drive has left FAULT."""
    from firmware.supervision import drive_recovery
    n = round(CONFIG.drives.fault_reset_timeout_s / 0.002)
    s = _state(FirmwareMode.FAULT)
    drive_recovery(s, _faulted("X"), True, CONFIG)
    for _ in range(n - 10):
        drive_recovery(s, _faulted("X"), False, CONFIG)
    assert drive_recovery(s, _faulted("X"), True, CONFIG) == (False, []) and s.fault_reset_pulse
    for _ in range(n - 2):  # (past the first press's time: the second's runs)
        assert drive_recovery(s, _faulted("X"), False, CONFIG) == (False, [])
    assert drive_recovery(s, _faulted(), False, CONFIG) == (True, ["drive X left its fault: the fault reset applies"])


def test_a_drive_whose_status_is_missing_while_the_reset_is_held_has_not_left_its_fault():
    """A lost TPDO1 is no news of the drive: the held reset waits (bit 7 still set) rather
    than read the drive as out of FAULT and apply (a break test: 50 ms of lost status frames
    cleared drive_fault for 38 ms with the drive still in it)."""
    from firmware.supervision import drive_recovery
    s = _state(FirmwareMode.FAULT)
    drive_recovery(s, _faulted("X"), True, CONFIG)
    for k in range(1, 6):
        assert drive_recovery(s, _present(drive_x=None), False, CONFIG) == (False, [])
        assert s.fault_resetting == ("X",) and s.fault_reset_pulse == (k < FAULT_RESET_ON_PERIODS)
    assert drive_recovery(s, _faulted(), False, CONFIG) == (True, ["drive X left its fault: the fault reset applies"])


def test_a_fault_reset_lapses_exactly_fault_reset_timeout_s_after_the_press_with_a_drive_still_in_fault():
    from firmware.supervision import drive_recovery
    t = CONFIG.drives.fault_reset_timeout_s
    n = round(t / 0.002)
    s = _state(FirmwareMode.FAULT)
    drive_recovery(s, _faulted("Y", "Z"), True, CONFIG)
    bits = [True]
    for _ in range(n - 1):
        assert drive_recovery(s, _faulted("Y", "Z"), False, CONFIG) == (False, [])
        bits.append(s.fault_reset_pulse)
    # a train until it lapses: set FAULT_RESET_ON_PERIODS, clear as many, a rising edge each time
    assert bits == [k % FAULT_RESET_TRAIN < FAULT_RESET_ON_PERIODS for k in range(n)]
    assert FAULT_RESET_ON_PERIODS >= 3  # (each set phase spans several SYNCs: a lost frame loses no edge)
    assert drive_recovery(s, _faulted("Y", "Z"), False, CONFIG) == (False, [
        f"drive Y, Z still in fault {t:g} s after the fault reset: the reset lapsed (the drive fault stays)"])
    assert s.fault_resetting == () and not s.fault_reset_pulse
    assert drive_recovery(s, _faulted("Y", "Z"), False, CONFIG) == (False, []) and not s.fault_reset_pulse


# -- drive_recovery: a drive configured again after it reset ---------------------------------------
def _recovering(**state):
    from firmware.supervision import NMT_OPERATIONAL
    s = _state(FirmwareMode.FAULT)
    s.nmt_states[:] = [NMT_OPERATIONAL] * 3
    for k, v in state.items():
        setattr(s, k, v)
    return s


ASKED_Y = ("fault reset: drive Y configured again (identity, SDO configuration, NMT start); the reset applies to "
           "its faults once it is operational")


@pytest.mark.parametrize("why", ["restarted", "pre-operational"])
def test_a_press_asks_for_a_drive_that_may_have_reset_or_is_not_operational_to_be_configured_again(why):
    from firmware.supervision import drive_recovery
    s = _recovering()
    if why == "restarted":
        s.drive_restarted[1] = True
    else:
        s.nmt_states[1] = 127
    assert drive_recovery(s, _present(), True, CONFIG) == (True, [ASKED_Y])
    assert s.reconfigure == ("Y",) and s.reconfiguring == ("Y",)
    assert s.reconfigure_wait == round(CONFIG.drives.reconfigure_timeout_s / 0.002)
    assert drive_recovery(s, _present(), False, CONFIG) == (False, [])
    assert s.reconfigure == ()  # asked in the press's period only


def test_a_press_with_every_drive_operational_asks_for_nothing():
    from firmware.supervision import drive_recovery
    s = _recovering()
    s.nmt_states[2] = None  # never heard: nothing to configure
    assert drive_recovery(s, _present(), True, CONFIG) == (True, [])
    assert s.reconfigure == () and s.reconfiguring == ()
    s = _recovering(mode=FirmwareMode.CONTROLLED_STOP)  # drives enabled: a drive in FAULT is not told (said)
    assert drive_recovery(s, _faulted("X"), True, CONFIG) == (True, [
        "fault reset during the controlled stop: drive X is in FAULT, which a press resets once the crane is at "
        "rest (press again then)"]) and s.fault_resetting == () and not s.fault_reset_pulse


def test_the_reset_applies_once_the_drive_is_configured_operational_and_its_tpdo1_back():
    from firmware.supervision import NMT_OPERATIONAL, drive_recovery
    s = _recovering()
    s.drive_restarted[1] = True
    drive_recovery(s, _present(), True, CONFIG)
    s.nmt_states[1] = 127
    assert drive_recovery(s, _present(drives_configured=frozenset({"Y"})), False, CONFIG) == (False, [])
    s.nmt_states[1] = NMT_OPERATIONAL
    assert drive_recovery(s, _present(drive_y=None), False, CONFIG) == (False, [])       # no TPDO1 yet
    assert drive_recovery(s, _present(), False, CONFIG) == (True, [
        "drive Y operational again after its configuration: the fault reset applies"])
    assert s.reconfiguring == () and not s.drive_restarted[1] and s.reconfigure_done == set()


def test_a_drive_operational_without_its_configuration_reported_is_not_back():
    from firmware.supervision import drive_recovery
    s = _recovering()
    s.drive_restarted[1] = True
    drive_recovery(s, _present(), True, CONFIG)
    for _ in range(3):  # operational with its TPDO1 (it started itself) but never reported configured
        assert drive_recovery(s, _present(), False, CONFIG) == (False, [])


def test_a_drive_that_could_not_be_configured_lapses_the_reset_at_once():
    from firmware.supervision import drive_recovery
    s = _recovering()
    s.drive_restarted[1] = s.drive_restarted[2] = True
    drive_recovery(s, _present(), True, CONFIG)
    # (pressed again in that period: the press under way, not applied to the rest)
    assert drive_recovery(s, _present(drives_not_configured=frozenset({"Z", "Y"})), True, CONFIG) == (False, [
        "drive Y, Z could not be configured again: the fault reset lapsed (the drive fault stays; press it again "
        "to retry)"])
    assert s.reconfiguring == () and s.reconfigure_wait == 0 and s.reconfigure_done == set()


def test_the_reconfiguration_lapses_exactly_reconfigure_timeout_s_after_the_press():
    from firmware.supervision import drive_recovery
    t = CONFIG.drives.reconfigure_timeout_s
    n = round(t / 0.002)
    s = _recovering()
    s.drive_restarted[0] = s.drive_restarted[1] = True
    assert drive_recovery(s, _present(), True, CONFIG) == (True, [ASKED_Y.replace("drive Y", "drive X, Y")])
    for _ in range(n - 1):
        assert drive_recovery(s, _present(), False, CONFIG) == (False, [])
    assert drive_recovery(s, _present(), False, CONFIG) == (False, [
        f"drive X, Y not operational {t:g} s after its configuration was asked: the fault reset lapsed (the drive "
        "fault stays)"])
    assert s.reconfiguring == () and s.reconfigure_done == set()
