"""The drives as CANopen nodes, supervised in the cycle (issue 16): their heartbeats (a
CiA 301 consumer: lost, a boot-up, a state other than operational), their EMCYs, the
drives' own consumer of the firmware's heartbeat, and the TPDO1's velocity differenced
over the periods that passed. Lockstep runs on the simulator (seeded), and the pure
parts on their own."""
import math

import pytest

from drivers.codec import Codec, Packer
from drivers.dbc import PERIOD_S
from drivers.frames import DrivePdoStatus, FirmwareMode, Heartbeat, LoadCell
from firmware.config import Config
from firmware.drive_feedback import DriveFeedback
from firmware.inputs import inputs_from_receiver
from firmware.inputs import receiver as make_receiver
from firmware.safety import F
from hil_sim import scenario as sc
from hil_sim.drives import DriveState
from hil_sim.experiments import common
from hil_sim.lockstep import Lockstep
from hil_sim.sim import OPERATIONAL as OPERATIONAL_STATE
from hil_sim.sim import Simulator

INTENT = {"cooperation": {"law": "intent"}}
FAULT_AT = 3.0


def _run(faults, seconds=5.0, events=()):
    scn = common.scenario("canopen", 1.25, seconds, 5, faults=faults,
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}, *events],
                          operator=[{"kind": "steady", "start_s": 2.0, "duration_s": 3.0, "force_x_N": 10.0}])
    ls = Lockstep(scn, common.config(INTENT))
    return ls, ls.run(seconds)


def _first(rec, text):
    return next((k * PERIOD_S for k, e in rec.events if text in e), None)


def _reboot_run(axis, events, seconds, config=None, faults=()):
    scn = common.scenario("canopen", 1.25, seconds, 5,
                          faults=[{"kind": "drive_reboot", "source": axis, "start_s": FAULT_AT}, *faults],
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}, *events],
                          operator=[{"kind": "steady", "start_s": 2.0, "duration_s": 3.0, "force_x_N": 10.0,
                                     "force_y_N": 8.0}])
    ls = Lockstep(scn, common.config({**INTENT, **(config or {})}))
    return ls, ls.run(seconds)


RESET = [{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"}]


@pytest.mark.parametrize("axis", "XYZ")
def test_a_drive_that_resets_mid_run_is_a_drive_fault_and_stops_the_crane(axis):
    ls, rec = _reboot_run(axis, [], 3.9)
    booted = _first(rec, f"drive {axis} booted")
    assert booted is not None and FAULT_AT <= booted <= FAULT_AT + 2 * PERIOD_S, rec.events
    assert _first(rec, "fault: drive_fault") == booted
    assert _first(rec, "mode: COOPERATION -> CONTROLLED_STOP") == booted
    assert _first(rec, f"drive {axis} is in NMT state PRE-OPERATIONAL") is not None
    # pre-operational it sends no TPDO1 (its timeout too) and takes no command
    assert ls.state.mode == FirmwareMode.FAULT and ls.state.faults & F.DRIVE_FAULT
    assert ls.state.faults & {"X": F.DRIVE_X_TIMEOUT, "Y": F.DRIVE_Y_TIMEOUT, "Z": F.DRIVE_Z_TIMEOUT}[axis]
    assert all(v == 0.0 for v in rec.commands[-1])
    assert ls.recovery is None  # nothing configures a drive before the operator's reset


def _positions(ls, rec):
    """(estimate, truth) of the carts' positions at the end, and the cable length's error
    there against its error before the reset (the truth's length is the payload's: the
    hook's offset apart)."""
    est, truth = ls.outputs.snapshot[0], ls.sim.truth()
    before = round(2.9 / PERIOD_S)
    offset = rec.signals[before]["cable_length_m"] - rec.truth[before]["length_m"]
    return ((est.cart_position_m[0], truth["x_m"]), (est.cart_position_m[1], truth["y_m"]),
            (est.cable_length_m - offset, truth["length_m"]))


@pytest.mark.parametrize("axis", "XYZ")
def test_one_reset_configures_a_drive_that_reset_again_and_its_position_carries_on(axis):
    """The operator's reset after a drive reset: the drive configured again (outside the
    period), operational, the reset applied when its TPDO1 is back (one press), start-up
    and homing again; its position counter restarted from 0, the firmware continues it
    from where the drive was, so the carts and the cable are where the firmware thinks.
    (The push under way when the drive reset leaves the payload swinging about the held
    cart; the force observer restarted by homing reads that swing for up to start_wait_s,
    and cooperation waits for it as it waits after any homing.)"""
    ls, rec = _reboot_run(axis, [*RESET, {"at_s": 5.0, "mode": "idle"}, {"at_s": 5.1, "mode": "cooperation"}], 7.0)
    asked = _first(rec, f"fault reset: drive {axis} configured again")
    configured = _first(rec, "configured again, NMT start sent")
    back = _first(rec, f"drive {axis} operational again after its configuration: the fault reset applies")
    reset = next((k * PERIOD_S for k, e in rec.events if e.startswith("reset: ")), None)
    assert asked is not None and 4.0 <= asked <= 4.0 + 2 * PERIOD_S, rec.events
    assert configured == asked and back is not None and asked < back < asked + 0.2
    assert reset == back and _first(rec, "mode: FAULT -> STARTUP") == back
    again = [k * PERIOD_S for k, e in rec.events if e in ("mode: STARTUP -> IDLE", "mode: IDLE -> COOPERATION")]
    assert len(again) == 4 and back < again[2] < again[3], rec.events  # homed again, then moving
    assert 5.1 <= again[3] <= 5.1 + common.config().cooperation.start_wait_s + 2 * PERIOD_S, rec.events
    assert ls.state.faults == 0 and ls.state.mode == FirmwareMode.COOPERATION, rec.events
    assert ls.sim.nmt[axis] == OPERATIONAL_STATE and ls.sim.sdo[axis].configured() == []
    for est, true in _positions(ls, rec):
        assert abs(est - true) < 0.005, _positions(ls, rec)
    assert ls.violations == []


def test_a_reset_lapses_when_the_drive_does_not_come_back():
    """Configured again, but its heartbeat never says operational (here: silent): the reset
    lapses after [drives] reconfigure_timeout_s, said, and the fault stays."""
    ls, rec = _reboot_run("Y", RESET, 5.0, config={"drives": {"reconfigure_timeout_s": 0.6}},
                          faults=[{"kind": "heartbeat_loss", "source": "Y", "start_s": 4.01}])
    lapsed = _first(rec, "drive Y not operational 0.6 s after its configuration was asked")
    assert lapsed is not None and abs(lapsed - (4.0 + 0.6)) <= 2 * PERIOD_S, rec.events
    assert not any(e.startswith("reset: ") for _, e in rec.events) and ls.state.mode == FirmwareMode.FAULT
    assert ls.state.faults & F.DRIVE_FAULT


def test_a_second_reset_while_one_is_held_asks_nothing_more():
    """Held for the drive, a press of the reset again does not configure it twice."""
    ls, rec = _reboot_run("X", [*RESET, {"at_s": 4.2, "fault_reset": "on"}, {"at_s": 4.3, "fault_reset": "off"}],
                          5.0, config={"drives": {"reconfigure_timeout_s": 0.6}},
                          faults=[{"kind": "heartbeat_loss", "source": "X", "start_s": 4.01, "duration_s": 0.9}])
    asked = [k for k, e in rec.events if e.startswith("fault reset: drive X configured again")]
    assert len(asked) == 1, rec.events


def test_an_emcy_is_a_drive_fault_said_in_words_and_its_reset_is_said_too():
    ls, rec = _run([{"kind": "drive_fault", "source": "Y", "start_s": FAULT_AT, "duration_s": 0.5}],
                   events=[{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"}])
    emcy = next(e for _, e in rec.events if "EMCY 0x" in e)
    assert emcy == "drive Y EMCY 0x1000 (Generic Error), error register 0x01 (generic)"
    assert _first(rec, "EMCY 0x1000") == _first(rec, "fault: drive_fault")
    reset = _first(rec, "drive Y EMCY error reset")
    assert reset is not None and 4.0 <= reset < 4.1  # the firmware's fault reset cleared the drive


def test_one_fault_reset_clears_a_drive_in_fault_once_it_has_left_it():
    """A drive in FAULT leaves it only on the control word's fault reset, sent in the
    press's period and taken at the next SYNC: the press is held until the drive's status
    word has left FAULT, then the reset applies (one press), and the crane starts again."""
    ls, rec = _run([{"kind": "drive_fault", "source": "Y", "start_s": FAULT_AT, "duration_s": 0.5}], 6.0,
                   events=[{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"}])
    told = _first(rec, "fault reset: drive Y told to reset its fault (control word bit 7)")
    left = _first(rec, "drive Y left its fault: the fault reset applies")
    assert told is not None and 4.0 <= told <= 4.0 + 2 * PERIOD_S, rec.events
    assert left is not None and told < left <= told + 3 * PERIOD_S, rec.events
    assert _first(rec, "reset: drive_fault") == left == _first(rec, "mode: FAULT -> STARTUP")
    press = round(told / PERIOD_S)
    assert ls.sim.drives["Y"].state.value != "fault"
    assert ls.state.faults == 0 and ls.state.mode != FirmwareMode.FAULT, rec.events
    assert rec.truth[press - 2]["drive_y"] == "fault"  # (in FAULT until the press)


def test_one_press_clears_a_drive_whose_fault_cause_goes_while_the_press_is_held():
    """The cause still there at the press, gone 0.05 s later (within fault_reset_timeout_s):
    the next rising edge of the bit-7 train resets the drive, and the press applies (a break
    test: with the bit held high the drive saw no new edge and a second press was needed)."""
    ls, rec = _run([{"kind": "drive_fault", "source": "Y", "start_s": FAULT_AT, "duration_s": 1.05}], 5.0,
                   events=[{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"}])
    told = _first(rec, "fault reset: drive Y told to reset its fault (control word bit 7)")
    left = _first(rec, "drive Y left its fault: the fault reset applies")
    assert told is not None and 4.0 <= told <= 4.0 + 2 * PERIOD_S, rec.events
    assert left is not None and FAULT_AT + 1.05 < left <= FAULT_AT + 1.05 + 0.03, rec.events
    assert _first(rec, "still in fault") is None, rec.events
    assert ls.state.faults == 0 and ls.state.mode != FirmwareMode.FAULT, rec.events


def test_a_second_press_while_a_drive_is_still_in_fault_resets_nothing_before_it_has_left():
    """A load cell timeout latched beside drive Y's FAULT, two presses 0.1 s apart, Y's cause
    gone at 4.2 s: the second press is the one under way, not a reset of the load cell's fault
    while Y is still in FAULT (a break test: it reset it at 4.102, Y left at 4.204); both are
    reset together once Y has left its fault."""
    ls, rec = _run([{"kind": "drive_fault", "source": "Y", "start_s": FAULT_AT, "duration_s": 1.2},
                    {"kind": "drop", "source": "LOAD_CELL", "start_s": 3.5, "duration_s": 0.1}], 5.0,
                   events=[{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.05, "fault_reset": "off"},
                           {"at_s": 4.1, "fault_reset": "on"}, {"at_s": 4.15, "fault_reset": "off"}])
    left = _first(rec, "drive Y left its fault: the fault reset applies")
    assert _first(rec, "fault: load_cell_timeout") is not None, rec.events
    assert left is not None and FAULT_AT + 1.2 < left <= FAULT_AT + 1.2 + 0.03, rec.events
    assert _first(rec, "reset: load_cell_timeout") == left, rec.events
    assert _first(rec, "still in fault") is None and ls.state.faults == 0, rec.events


def test_a_press_while_a_faulted_drive_is_silent_does_not_say_its_fault_is_gone():
    """Drive Y in FAULT (its cause until 4.5 s), its status frames lost from 3.9 to 4.01 s (its
    timeout latched), the press at 4.0 s: the drive fault is not reset while Y is in FAULT (a
    break test: "reset: drive_fault" at 4.002, "fault: drive_fault" again at 4.010)."""
    ls, rec = _run([{"kind": "drive_fault", "source": "Y", "start_s": FAULT_AT, "duration_s": 1.5},
                    {"kind": "drop", "source": "DRIVE_Y_STATUS", "start_s": 3.9, "duration_s": 0.11}], 4.4,
                   events=[{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"}])
    assert _first(rec, "fault: drive_y_timeout") is not None, rec.events
    assert not any(e.startswith("reset: ") and "drive_fault" in e for _, e in rec.events), rec.events
    assert ls.state.faults & F.DRIVE_FAULT and ls.state.mode == FirmwareMode.FAULT


def test_a_fault_reset_during_the_controlled_stop_is_not_held_and_a_later_one_clears():
    """During the controlled stop the drives are enabled (the stop's ramp): the control
    word carries no fault-reset bit, so the press is not held for the drive (nor said to
    be sent); once the crane is at rest in FAULT, a press clears the drive's fault."""
    ls, rec = _run([{"kind": "drive_fault", "source": "X", "start_s": FAULT_AT, "duration_s": 0.01}], 5.0,
                   events=[{"at_s": FAULT_AT + 0.05, "fault_reset": "on"}, {"at_s": FAULT_AT + 0.1, "fault_reset": "off"},
                           {"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"}])
    told = [k * PERIOD_S for k, e in rec.events if e.startswith("fault reset: drive X told to reset its fault")]
    assert len(told) == 1 and 4.0 <= told[0] <= 4.0 + 2 * PERIOD_S, rec.events
    assert _first(rec, "still in fault") is None, rec.events
    assert _first(rec, "drive X left its fault") is not None and ls.state.faults == 0, rec.events


def test_a_fault_reset_lapses_while_the_drive_stays_in_fault():
    """The drive's fault still there (its cause not gone): the held reset lapses after
    [drives] fault_reset_timeout_s, said, and nothing is reset; a later press once the
    cause is gone clears it."""
    ls, rec = _run([{"kind": "drive_fault", "source": "Y", "start_s": FAULT_AT, "duration_s": 1.5}], 6.0,
                   events=[{"at_s": 4.0, "fault_reset": "on"}, {"at_s": 4.1, "fault_reset": "off"},
                           {"at_s": 5.0, "fault_reset": "on"}, {"at_s": 5.1, "fault_reset": "off"}])
    told = _first(rec, "fault reset: drive Y told to reset its fault")
    timeout = ls.config.drives.fault_reset_timeout_s
    lapsed = _first(rec, f"drive Y still in fault {timeout:g} s after the fault reset")
    assert told is not None and lapsed is not None, rec.events
    assert abs(lapsed - told - timeout) <= PERIOD_S, (told, lapsed)
    assert not any(e.startswith("reset: ") and k * PERIOD_S < 5.0 for k, e in rec.events), rec.events
    assert _first(rec, "drive Y left its fault") is not None and _first(rec, "drive Y left its fault") > 5.0
    assert ls.state.faults == 0, rec.events


def test_a_lost_drive_heartbeat_is_a_drive_fault_after_its_consumer_time():
    ls, rec = _run([{"kind": "heartbeat_loss", "source": "Z", "start_s": FAULT_AT}])
    timeout = ls.config.drives.heartbeat_timeout_s
    producer = ls.codec.specs["HB_DRIVE_Z"].schedule.divider * PERIOD_S  # 50 ms
    lost = _first(rec, "drive Z: heartbeat lost")
    # the last heartbeat came at most one producer period before the loss began
    assert lost is not None and FAULT_AT + timeout - producer <= lost <= FAULT_AT + timeout + 2 * PERIOD_S
    assert _first(rec, "fault: drive_fault") == lost
    assert ls.state.faults & F.DRIVE_FAULT and not ls.state.faults & F.DRIVE_Z_TIMEOUT  # its PDOs went on


def test_heartbeat_consumer_time_is_the_configured_one():
    scn = common.scenario("canopen", 1.25, 4.0, 5, faults=[{"kind": "heartbeat_loss", "source": "X",
                                                            "start_s": FAULT_AT}])
    times = []
    for timeout in (0.125, 0.4):
        ls = Lockstep(scn, common.config({**INTENT, "drives": {"heartbeat_timeout_s": timeout}}))
        times.append(_first(ls.run(4.0), "drive X: heartbeat lost"))
    assert times[1] - times[0] == pytest.approx(0.4 - 0.125, abs=0.05 + 2 * PERIOD_S)


def test_drives_stop_on_their_own_when_the_firmwares_heartbeat_stops():
    """The drive's consumer of the firmware's heartbeat (0x1016) runs out: 0x6007's quick
    stop, and EMCY 0x8130 (heartbeat lost) from each drive."""
    scn = sc.from_dict({"drives": {"heartbeat_consumer_s": 0.03}})
    sim = Simulator(scn)
    codec = sim.codec
    packer = Packer(codec)
    for d in sim.drives.values():
        d.state = DriveState.OPERATION_ENABLED
    seen, stopped_at, last = [], None, None
    for k in range(200):
        frames = sim.period()
        seen += [codec.by_id[m.arbitration_id].name for m in frames if m.arbitration_id in codec.by_id]
        if stopped_at is None and any(d.state != DriveState.OPERATION_ENABLED for d in sim.drives.values()):
            stopped_at = k
        if k < 100 and k % 5 == 0:  # the firmware's heartbeat every 10 ms, then none
            sim.on_frame(packer.pack("HB_FIRMWARE", Heartbeat(5)))
            last = k
        for d in sim.drives.values():
            d.cycles_since_command = 0  # commands keep coming: only the heartbeat stops
    consumer = round(0.03 / PERIOD_S)
    # the consumer time after the last heartbeat, not before, not much after
    assert stopped_at is not None and last + consumer <= stopped_at <= last + consumer + 2, (last, stopped_at)
    assert all(d.state != DriveState.OPERATION_ENABLED for d in sim.drives.values())
    assert {"DRIVE_X_EMCY", "DRIVE_Y_EMCY", "DRIVE_Z_EMCY"} <= set(seen)


def test_heartbeat_monitoring_starts_with_the_first_heartbeat_heard():
    """A drive whose heartbeat was never heard is not lost (CiA 301): its TPDO1's timeout
    watches it. Pure cycle over the simulator in lockstep with no drive heartbeat at all."""
    scn = common.scenario("canopen", 1.25, 3.0, 5, faults=[{"kind": "heartbeat_loss", "source": a, "start_s": 0.0}
                                                           for a in "XYZ"],
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}])
    ls = Lockstep(scn, common.config(INTENT))
    rec = ls.run(3.0)
    assert ls.state.faults == 0 and ls.state.mode == FirmwareMode.COOPERATION, rec.events
    assert ls.state.nmt_states == [None, None, None]


def _startup_run(start_s, duration_s, seconds=3.0):
    scn = common.scenario("canopen", 1.25, seconds, 5,
                          faults=[{"kind": "heartbeat_loss", "source": "Y", "start_s": start_s,
                                   "duration_s": duration_s}])
    ls = Lockstep(scn, common.config(INTENT))
    return ls, ls.run(seconds)


def test_a_drive_heartbeat_that_stalls_during_start_up_is_waited_for_not_a_fault():
    """In start-up (drives disabled, nothing moves) a drive's heartbeat may stall for a
    moment, as a process starting on a loaded machine does (CI saw a 100 ms stall trip it):
    said, not latched; start-up leaves only when the drive is heard operational again."""
    base_ls, base = _startup_run(0.0, 0.0)
    idle_base = _first(base, "mode: STARTUP -> IDLE")
    ls, rec = _startup_run(0.2, 0.6)
    lost, back = _first(rec, "drive Y: heartbeat lost"), _first(rec, "drive Y: heartbeat back, NMT state OPERATIONAL")
    idle = _first(rec, "mode: STARTUP -> IDLE")
    assert lost is not None and back is not None and lost < back, rec.events
    assert _first(rec, "fault: drive_fault") is None and ls.state.faults == 0, rec.events
    assert idle_base is not None and idle is not None and idle >= back
    assert idle >= idle_base - 1e-9  # the loss never hurried start-up
    assert idle_base < 0.8 or idle - back < 0.1  # (the loss spans the normal start-up: it waited)


def test_a_drive_heartbeat_still_lost_when_the_start_up_grace_ends_is_a_drive_fault():
    ls, rec = _startup_run(0.2, 10.0)
    fault = _first(rec, "fault: drive_fault")
    assert fault is not None and abs(fault - 2.0) <= 2 * PERIOD_S, rec.events  # STARTUP_GRACE_S
    assert _first(rec, "mode: STARTUP -> IDLE") is None and ls.state.mode == FirmwareMode.FAULT


def test_the_velocity_is_differenced_over_the_periods_a_lost_frame_spans():
    fb = DriveFeedback(100_000.0)
    assert fb.step(DrivePdoStatus(0x27, 0), True, 0).velocity_mps == 0.0     # nothing to difference yet
    st = fb.step(DrivePdoStatus(0x27, 100), True, 1)                       # 1 mm in one period
    assert st.velocity_mps == pytest.approx(0.5) and st.position_m == pytest.approx(0.001)
    assert fb.step(DrivePdoStatus(0x27, 100), False, 2) is st              # not fresh: the same
    st = fb.step(DrivePdoStatus(0x27, 300), True, 3)                       # 2 mm over two periods
    assert st.velocity_mps == pytest.approx(0.5)
    assert fb.step(None, False, 4) is None


def _firmware_receiver():
    """The firmware's receiver (default configuration) and a packer for the nodes' frames."""
    codec = Codec()
    return make_receiver(codec, Config()), Packer(codec)


def _late_drive(fb, frames):
    """``frames``: per period (fresh counts or None, answers so far); the velocities seen."""
    out = []
    for period, (counts, answers) in enumerate(frames):
        st = fb.step(DrivePdoStatus(0x27, counts if counts is not None else 0), counts is not None, period, answers)
        out.append(st.velocity_mps)
    return out


def test_a_late_drive_answer_spans_the_periods_its_answers_count_not_the_windows():
    """A drive 0.5 m/s steady (100 counts a period), late once: no answer in period 2's
    window, its answer to SYNC 2 drained late in period 3 (counted, not used), its answer
    to SYNC 3 in period 4's window. Two periods' travel: read as 0.5 m/s, not a third slower
    over the three periods since the last frame used (a spike of the winch acceleration);
    then in step again."""
    fb = DriveFeedback(100_000.0)
    v = _late_drive(fb, [(0, 1), (100, 2), (None, 2), (None, 3), (300, 4), (500, 6), (600, 7)])
    assert v[1:] == pytest.approx([0.5] * 6)
    # without the answers counted (None): the old reading, a third slow then fast
    fb = DriveFeedback(100_000.0)
    v = [fb.step(DrivePdoStatus(0x27, c or 0), c is not None, k).velocity_mps
         for k, c in enumerate([0, 100, None, None, 300, 500, 600])]
    assert v[4] == pytest.approx(0.5 * 2 / 3) and v[5] == pytest.approx(1.0)


def test_a_lost_drive_answer_still_spans_the_periods_that_passed():
    """No answer to SYNC 2 at all (lost): period 3's frame is two periods' travel, and
    fewer answers than periods must not make it one (1 m/s)."""
    fb = DriveFeedback(100_000.0)
    v = _late_drive(fb, [(0, 1), (100, 2), (None, 2), (300, 3), (400, 4)])
    assert v[1:] == pytest.approx([0.5] * 4)


def test_answers_and_periods_far_apart_leave_the_periods_to_say():
    """A drive silent for ten periods (its answers never came): its next frame is the
    average over the ten, whatever the last velocity was (MAX_AMBIGUITY)."""
    fb = DriveFeedback(100_000.0)
    v = _late_drive(fb, [(0, 1), (100, 2)] + [(None, 2)] * 9 + [(200, 3)])
    assert v[-1] == pytest.approx(0.5 / 10)
    # within the ambiguity: the span nearest the last velocity (one period's travel after
    # three windows without its answer: a drive that slowed from 0.5 to 0.125 m/s in 8 ms
    # would be a crane's drive braking at 47 m/s^2)
    fb = DriveFeedback(100_000.0)
    v = _late_drive(fb, [(0, 1), (100, 2), (None, 2), (None, 2), (None, 2), (200, 3)])
    assert v[-1] == pytest.approx(0.5)
    # a standing drive is the same whatever the span
    fb = DriveFeedback(100_000.0)
    v = _late_drive(fb, [(0, 1), (0, 2), (None, 2), (None, 3), (0, 4)])
    assert v == pytest.approx([0.0] * 5)


def test_a_late_answer_then_a_lost_one_is_still_read_right():
    """(helper-17's) 0.5 m/s steady; SYNCs 6-8 unanswered, SYNC 9's answer in period 10's
    window, SYNC 10's lost, SYNC 11's on time: the first spans four periods, not five; the
    next, whose two counts agree on one, spans two (the period before it was a choice)."""
    fb = DriveFeedback(100_000.0)
    frames = [(100 * k, k) for k in range(6)] + [(None, 5)] * 4 + [(900, 6), (1100, 7), (1200, 8), (1300, 9)]
    assert _late_drive(fb, frames)[1:] == pytest.approx([0.5] * 13)


def test_a_standing_drive_keeps_its_periods_on_the_clock():
    """(helper-17's) standing still every span reads zero: the one the periods say is taken,
    so answers lost meanwhile leave nothing behind: its first move reads at its speed, not
    over the lost periods too."""
    fb = DriveFeedback(100_000.0)
    frames = [(0, 1), (0, 2), (None, 2), (None, 2), (None, 2), (0, 3), (0, 4), (5, 5), (15, 6)]
    v = _late_drive(fb, frames)
    assert v[-2:] == pytest.approx([0.025, 0.05])


def test_a_wrong_choice_does_not_keep_itself_going():
    """A span chosen on a wrong last velocity (here a duplicate answer and a late one made
    0.5 m/s read as 0.25) is not widened again on the next frame: the counts, agreeing, say."""
    fb = DriveFeedback(100_000.0)
    frames = [(0, 1), (100, 2), (200, 3), (None, 4), (400, 5)] + [(400 + 100 * k, 5 + k) for k in range(1, 6)]
    v = _late_drive(fb, frames)
    assert v[-4:] == pytest.approx([0.5] * 4)


def _bus_fuzz(seed: int, n: int = 3000, pause_p: float = 0.03) -> float:
    """A drive's motion within crane accelerations (2 m/s^2) answered over a bus whose
    answers come late (drained), in the next window, lost or twice, and a loop that misses
    up to 3 periods at times; the worst velocity error of the frames used, m/s."""
    import random

    rng, cpm, dt = random.Random(seed), 100_000.0, PERIOD_S
    v = pos = target = 0.0
    p = []
    for k in range(n):
        if k % 300 == 0:
            target = rng.choice([0.0, 0.5, -0.5, 0.2, -0.05, 0.02])
        v += max(-2.0, min(2.0, (target - v) / 0.2)) * dt
        pos += v * dt * cpm
        p.append(round(pos))
    (rx, packer), fb = _firmware_receiver(), DriveFeedback(cpm)
    drain, following, worst, period, k = [], [], 0.0, 0, 0
    while k < n - 5:
        skip = rng.randint(1, 3) if rng.random() < pause_p else 0
        k, period = k + skip, period + 1 + skip
        for c in drain:
            rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, c)), late=True)
        window, drain, following = following, [], []
        r = rng.random()
        if r < 0.06:
            drain.append(p[k])
        elif r < 0.12:
            following.append(p[k])
        elif r < 0.14:
            pass  # lost
        else:
            window = window + ([p[k]] * (2 if r < 0.16 else 1))
        last_k = k if window and window[-1] == p[k] else k - 1
        for c in window:
            rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, c)))
        inp = inputs_from_receiver(rx, period)
        if inp.drive_x is not None:
            st = fb.step(inp.drive_x, "DRIVE_X_STATUS" in inp.fresh, period, inp.drive_answers[0])
            if "DRIVE_X_STATUS" in inp.fresh and last_k > 0:
                worst = max(worst, abs(st.velocity_mps - (p[last_k] - p[last_k - 1]) / cpm / dt))
        rx.tick()
        k += 1
    return worst


def test_over_a_bus_late_lost_and_doubled_at_random_the_velocity_stays_near_the_truth():
    """(helper-17's search, as a test) 20 seeds: the worst error 0.05 m/s (a quantum of the
    counts is 0.005); by the periods alone it was 0.8 m/s, and a choice widened on every
    frame held some at half their speed for periods on end."""
    assert max(_bus_fuzz(seed) for seed in range(20)) < 0.05
    # a loop that misses periods one step in ten (far past the late wake-up fault's rate):
    # 0.14 m/s at worst over 30 seeds; without the frame after a choice widened, 0.36
    assert max(_bus_fuzz(seed, pause_p=0.1) for seed in range(30)) < 0.2


def test_the_drives_answers_are_counted_late_ones_included():
    """What the cycle's inputs carry for ``drive_feedback``: every TPDO1 of each drive so
    far, those drained late too, a bad one not."""
    rx, packer = _firmware_receiver()
    msg = packer.pack("DRIVE_Y_STATUS", DrivePdoStatus(0x27, 5))
    rx.feed(msg, late=True)
    rx.feed(msg)
    bad = msg.__class__(arbitration_id=msg.arbitration_id, data=msg.data[:3], is_extended_id=False)
    rx.feed(bad)
    inp = inputs_from_receiver(rx, 0)
    assert inp.drive_answers == (0, 2, 0)
    assert inp.fresh == {"DRIVE_Y_STATUS"}


def test_counts_per_metre_come_from_the_site_configuration():
    """The same motion with the drives' counts per metre doubled (a site whose encoders
    count twice as fine): the firmware sees the same metres."""
    results = []
    for cpm in (100_000.0, 200_000.0):
        scn = common.scenario("canopen", 1.25, 3.0, 5, drives={"cart_count_m": 1 / cpm, "winch_count_m": 1 / cpm},
                              pendant_events=[{"at_s": 0.8, "mode": "cooperation"}],
                              operator=[{"kind": "steady", "start_s": 1.5, "duration_s": 1.0, "force_x_N": 10.0}])
        ls = Lockstep(scn, common.config({**INTENT, "drives": {f"counts_per_m_{a}": cpm for a in "xyz"}}))
        rec = ls.run(3.0)
        results.append((rec.truth[-1]["x_m"], ls.outputs.snapshot[0].cart_position_m[0]))
    (true1, est1), (true2, est2) = results
    assert true1 - 1.65 > 0.05                                  # it moved
    assert abs(est1 - true1) < 1e-3 and abs(est2 - true2) < 1e-3  # a period's feedback delay at most
    assert math.isclose(true1, true2, abs_tol=0.01)


def test_a_heartbeat_drained_before_sync_is_used_not_late():
    """Heartbeats and EMCYs come on the nodes' own timers, often outside the SYNC window:
    drained before the next SYNC they are still used (as late frames they would never be,
    and a drive would seem lost while it beats on)."""
    rx, packer = _firmware_receiver()
    rx.feed(packer.pack("HB_DRIVE_X", Heartbeat(5)), late=True)
    rx.feed(packer.pack("LOAD_CELL", LoadCell(400.0, 0)), late=True)
    inp = inputs_from_receiver(rx, 0)
    assert inp.drive_heartbeats[0] == Heartbeat(5)
    assert inp.load_cell is None and rx["LOAD_CELL"].health.late_frames == 1  # a SYNC answer late: not used
    assert rx["HB_DRIVE_X"].health.late_frames == 0


def test_a_late_pendant_frame_is_the_operators_word_used_not_late():
    """The pendant answers every 25th SYNC; after its window (a loaded bench: a quarter of
    its frames) it is still the operator's latest word: a fault reset held for two frames,
    both late, is seen, and so is a dead-man's release (thrown as late, a press went
    unseen and a pendant that kept sending timed out)."""
    from drivers.frames import Pendant
    rx, packer = _firmware_receiver()
    for k, (reset, deadman) in enumerate([(0, 1), (1, 1), (0, 0)]):
        rx.feed(packer.pack("PENDANT", Pendant(deadman, 2, 0, reset, 0, 1.0, 1.0, 1.0)), late=True)
        inp = inputs_from_receiver(rx, k)
        assert "PENDANT" in inp.fresh and inp.pendant.fault_reset == reset and inp.pendant.deadman == deadman
        rx.tick()
    assert rx["PENDANT"].health.late_frames == 0 and rx["PENDANT"].health.frames_ok == 3


def test_a_second_tpdo1_in_a_period_is_counted_and_the_newest_used():
    """A standard drive answers each SYNC with one TPDO1 and no counter: a second one in
    the same period is counted (a replay, a duplicate, or on a slow bench the last SYNC's
    answer come late, followed by this one's, as an alive counter would have allowed);
    the newest is used. Rejected as a repeat, a bench whose simulator answers late at
    times faulted implausible_physics in make run (the stale one used, this one thrown)."""
    rx, packer = _firmware_receiver()
    assert rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 990))) == "DRIVE_X_STATUS"  # late
    assert rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 1000))) == "DRIVE_X_STATUS"
    inp = inputs_from_receiver(rx, 0)
    assert inp.drive_x.position_actual == 1000 and inp.e2e_errors == 0
    assert rx["DRIVE_X_STATUS"].health.duplicates == 1 and rx["DRIVE_X_STATUS"].health.repeats == 0
    rx.tick()
    assert rx.feed(packer.pack("DRIVE_X_STATUS", DrivePdoStatus(0x27, 1010))) == "DRIVE_X_STATUS"
    assert rx["DRIVE_X_STATUS"].health.duplicates == 1  # one a period is no duplicate


def test_a_drive_whose_counter_restarted_continues_from_its_last_position():
    fb = DriveFeedback(1000.0)
    fb.step(DrivePdoStatus(0x27, 1500), True, 0)
    assert fb.step(DrivePdoStatus(0x27, 1502), True, 1).position_m == pytest.approx(1.502)
    fb.rereference()                      # its boot-up: the counter may start from 0 again
    held = fb.step(DrivePdoStatus(0x27, 1502), False, 2)  # no fresh frame yet: the last one held
    assert held.position_m == pytest.approx(1.502)
    # 3 counts since its restart (its travel while it was down): from the last position on,
    # the velocity the average over the periods that passed
    first = fb.step(DrivePdoStatus(0x40, 3), True, 500)
    assert first.position_m == pytest.approx(1.505) and first.velocity_mps == pytest.approx(0.003 / (499 * PERIOD_S))
    nxt = fb.step(DrivePdoStatus(0x27, 5), True, 501)
    assert nxt.position_m == pytest.approx(1.507) and nxt.velocity_mps == pytest.approx(0.002 / PERIOD_S)
    # it had not restarted after all (an absolute encoder, an NMT state change): counted as it was
    fb.rereference()
    kept = fb.step(DrivePdoStatus(0x27, 9), True, 600)
    assert kept.position_m == pytest.approx(1.511)
    # a boot-up before any position was known: nothing to continue, its counts as they come
    fresh = DriveFeedback(1000.0)
    fresh.rereference()
    assert fresh.step(DrivePdoStatus(0x27, 700), True, 0).position_m == pytest.approx(0.7)


def _reset_run(seconds, events, operator, **sections):
    scn = common.scenario("canopen", 1.25, seconds, 5, faults=[{"kind": "drive_reboot", "source": "Y", "start_s": 3.0}],
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"}, *events], operator=operator, **sections)
    return Lockstep(scn, common.config(INTENT))


@pytest.mark.parametrize("how", ["boot-up hidden by the next heartbeat", "its first TPDO1 with the boot-up"])
def test_a_reset_the_cycle_does_not_see_as_a_boot_up_keeps_the_position(how):
    """(a) the boot-up and the first pre-operational heartbeat in one period (the receiver
    keeps the latest: 5 -> 127, never 0); (b) a drive that starts itself, its first TPDO1
    (counted from 0) in the period of its boot-up. Either way the trolley must stay where
    it is, for the firmware as for the truth, and be driven within its workspace after."""
    ls = _reset_run(12.0, [*RESET, {"at_s": 5.0, "mode": "idle"}, {"at_s": 5.1, "mode": "cooperation"}],
                    [{"kind": "steady", "start_s": 2.0, "duration_s": 1.0, "force_y_N": 8.0},
                     {"kind": "hold_speed", "start_s": 5.5, "duration_s": 6.0, "speed_y_mps": 0.3, "max_force_N": 60.0}])
    sim = ls.sim
    if how.startswith("boot-up hidden"):
        period, hb = sim.period, ls.codec.specs["HB_DRIVE_Y"].frame_id

        def with_heartbeat():
            out = period()
            if any(m.arbitration_id == hb and m.data[0] == 0 for m in out):
                out.append(sim.packer.pack("HB_DRIVE_Y", Heartbeat(127)))
            return out
        sim.period = with_heartbeat
    else:
        reboot = sim.reboot

        def self_starting(axis):
            reboot(axis)
            sim.nmt[axis] = OPERATIONAL_STATE
        sim.reboot = self_starting
    rec = ls.run(12.0)
    assert _first(rec, "fault: drive_fault") is not None
    ys = [r["y_m"] for r in rec.truth]
    est = ls.outputs.snapshot[0].cart_position_m[1]
    assert abs(est - ys[-1]) < 0.005, (est, ys[-1])
    assert max(ys) <= ls.config.geometry.workspace_y_m, max(ys)
    assert ls.violations == []


def test_a_drive_that_started_itself_after_its_reset_is_configured_again():
    """Back operational on its own with its factory values: the reset configures it anyway."""
    ls = _reset_run(5.0, RESET, [{"kind": "steady", "start_s": 2.0, "duration_s": 1.0, "force_y_N": 8.0}])
    sim, due = ls.sim, {}
    reboot, advance = sim.reboot, sim.advance

    def factory_reboot(axis):
        reboot(axis)
        due[axis] = sim.cycle + 20
        sim.sdo[axis].set_value(0x1016, 1, 0)
        sim.sdo[axis].set_value(0x6007, 0, 1)

    def self_start():
        advance()
        for a, c in list(due.items()):
            if sim.cycle >= c:
                sim.nmt[a] = OPERATIONAL_STATE
                del due[a]
    sim.reboot, sim.advance = factory_reboot, self_start
    rec = ls.run(5.0)
    assert _first(rec, "fault reset: drive Y configured again") is not None, rec.events
    assert sim.sdo["Y"].value(0x1016, 1) != 0 and sim.sdo["Y"].value(0x6007) == 3
    assert ls.state.faults == 0


def test_a_drive_silent_after_its_reset_is_configured_again_and_its_heartbeat_returns():
    """Reset to the EDS's defaults (nothing stored): 0x1017 = 0, no heartbeat at all after
    its boot-up; the reset configures it (0x1017 written) and it is heard operational."""
    ls = _reset_run(6.0, RESET, [{"kind": "steady", "start_s": 2.0, "duration_s": 1.0, "force_y_N": 8.0}])
    stored = ls.sim.sdo["Y"].stored
    for key in [k for k in stored if k[0] != 0x1018]:
        del stored[key]
    rec = ls.run(6.0)
    assert _first(rec, "drive Y: heartbeat lost") is not None
    assert _first(rec, "fault reset: drive Y configured again") is not None, rec.events
    assert ls.state.nmt_states[1] == 5 and ls.state.faults == 0, rec.events


@pytest.mark.parametrize("speed", [0.3, 0.9])
def test_a_drive_that_resets_at_speed_is_recovered_by_one_press_where_it_really_is(speed):
    """The bridge at speed when its drive resets: it stops on its own meanwhile, the travel
    while its drive was down is counted, and no estimate is left disturbed by the drive's
    silence (its acceleration, the position-against-velocity check): one press recovers."""
    scn = common.scenario("canopen", 1.25, 6.0, 5, faults=[{"kind": "drive_reboot", "source": "X", "start_s": 3.0}],
                          pendant_events=[{"at_s": 0.8, "mode": "cooperation"},
                                          {"at_s": 5.0, "fault_reset": "on"}, {"at_s": 5.1, "fault_reset": "off"}],
                          operator=[{"kind": "hold_speed", "start_s": 1.0, "duration_s": 2.2, "speed_x_mps": speed,
                                     "max_force_N": 120.0, "gain_Nspm": 300.0}], gantry={"x_m": 0.6})
    ls = Lockstep(scn, common.config(INTENT))
    rec = ls.run(6.0)
    assert abs(rec.truth[round(3.0 / PERIOD_S)]["vx_mps"]) > 0.5 * speed  # moving when it reset
    assert _first(rec, "fault: implausible_physics") is None, rec.events
    assert _first(rec, "mode: FAULT -> STARTUP") is not None and ls.state.faults == 0, rec.events
    est, true = ls.outputs.snapshot[0].cart_position_m[0], ls.sim.truth()["x_m"]
    assert abs(est - true) < 0.005, (est, true)
    assert max(abs(a) for a in (r["cart_ax_mps2"] for r in rec.signals[round(4.9 / PERIOD_S):])) < 3.0


def test_an_emcy_error_and_its_reset_in_one_period_is_still_a_drive_fault():
    """helper-15: two EMCYs drained in one period, an error then its reset: the cycle saw
    only the reset (no fault). The error is the period's EMCY."""
    from drivers.frames import Emcy
    ls, rec = _run([], seconds=2.0)
    packer = Packer(ls.codec)
    period = ls.sim.period

    def with_emcys():
        out = period()
        if ls.sim.cycle == round(2.5 / PERIOD_S):
            out += [packer.pack("DRIVE_Y_EMCY", Emcy(0x2310, 0x03, 0)), packer.pack("DRIVE_Y_EMCY", Emcy(0, 0, 0))]
        return out
    ls.sim.period = with_emcys
    rec = ls.run(1.0)
    assert any("drive Y EMCY 0x2310" in e for _, e in rec.events), rec.events
    assert ls.state.faults & F.DRIVE_FAULT


@pytest.mark.parametrize("fault_at", [3.5, 4.0])
def test_one_press_recovers_a_drive_that_rebooted_and_is_in_fault_too(fault_at):
    """A drive that reset mid-run and was also in FAULT (before the press, or during its
    configuration again): the press configures it, then resets its fault (bit 7, held until
    it has left FAULT), then applies: one press (a break test: the reset applied at once and
    drive_fault stayed, a second press was needed)."""
    ls, rec = _reboot_run("X", RESET, 6.0,
                          faults=[{"kind": "drive_fault", "source": "X", "start_s": fault_at, "duration_s": 0.02}])
    told = _first(rec, "drive X told to reset its fault")
    left = _first(rec, "drive X left its fault: the fault reset applies")
    assert told is not None and left is not None and 4.0 < told <= left < 4.0 + 0.5, rec.events
    assert ls.state.faults == 0 and ls.state.mode != FirmwareMode.FAULT, rec.events
