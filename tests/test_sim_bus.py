"""The simulator's drives and fault injectors, checked on a bus (python-can's
virtual bus: what the firmware would receive), and lockstep repeatability."""
import dataclasses
import hashlib
import random

import can
import numpy as np
import pytest

from drivers.bus import BusConfig, open_bus
from drivers.codec import Codec, Packer
from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION, CW_FAULT_RESET, CW_SHUTDOWN, CW_SWITCH_ON, DriveCommand, StatusWord
from drivers.receiver import Receiver
from firmware.outputs import drive_pdo
from hil_sim import scenario
from hil_sim.drives import DriveState
from hil_sim.lockstep import Lockstep
from hil_sim.sim import Simulator

SENSORS = ("CABLE_ANGLE", "WINCH_SENSOR", "LOAD_CELL", "ACCELEROMETER", "DRIVE_X_STATUS",
           "DRIVE_Y_STATUS", "DRIVE_Z_STATUS", "PENDANT")


class Bench:
    """The simulator on one end of a virtual bus, a firmware-side receiver on the other."""

    def __init__(self, faults=(), **sections):
        self.codec = Codec()
        self.sim = Simulator(scenario.from_dict({**sections, "faults": list(faults)}), self.codec)
        name = f"simbus-{id(self)}"
        self.sim_port = open_bus(BusConfig("virtual", name))
        self.fw_port = open_bus(BusConfig("virtual", name))
        self.rx = Receiver(self.codec, {n: 3 for n in SENSORS[:-1]} | {"PENDANT": 75})
        self.packer = Packer(self.codec)
        self.log = []  # (cycle, name or None, msg)

    def cycle(self, commands=None):
        """One SYNC: the sim answers on the bus; the firmware side receives and checks."""
        for msg in self.sim.period():
            self.sim_port.send(msg)
        while (msg := self.fw_port.recv(0.0)) is not None:
            self.log.append((self.sim.cycle, self.rx.feed(msg), msg))
        self.rx.tick()
        for axis, cmd in (commands or {}).items():
            self.sim_port.bus  # noqa: B018  (commands travel firmware -> sim)
            self.fw_port.send(self.packer.pack(f"DRIVE_{axis}_CMD", drive_pdo(cmd, COUNTS_PER_M)))
        while (msg := self.sim_port.recv(0.0)) is not None:
            self.sim.on_frame(msg)

    def run(self, seconds, commands=None):
        for _ in range(round(seconds / 0.002)):
            self.cycle(commands)

    def close(self):
        self.sim_port.close()
        self.fw_port.close()


@pytest.fixture
def bench_factory():
    made = []

    def make(*a, **kw):
        b = Bench(*a, **kw)
        made.append(b)
        return b
    yield make
    for b in made:
        b.close()


COUNTS_PER_M = 100_000  # the simulator's drive encoders (10 um counts)
ENABLE = {a: DriveCommand(int(CW_ENABLE_OPERATION), 0.0) for a in "XYZ"}


def enable(b):
    for word in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION):
        b.run(0.01, {a: DriveCommand(int(word), 0.0) for a in "XYZ"})
    assert all(d.state == DriveState.OPERATION_ENABLED for d in b.sim.drives.values())


def test_every_node_answers_every_sync(bench_factory):
    b = bench_factory()
    b.run(0.2)
    names = [n for _, n, _ in b.log]
    for name in SENSORS[:-1]:
        assert names.count(name) == 100
    assert names.count("PENDANT") == 4  # every 25th SYNC
    assert all(m.health.errors() == 0 for m in b.rx.monitors.values())


def test_drive_follows_its_command_through_the_state_machine(bench_factory):
    b = bench_factory()
    enable(b)
    b.run(2.0, {"X": DriveCommand(int(CW_ENABLE_OPERATION), 0.3), "Y": ENABLE["Y"], "Z": ENABLE["Z"]})
    st = b.rx.latest("DRIVE_X_STATUS")
    assert st.status_word & StatusWord.OPERATION_ENABLED and st.status_word & StatusWord.REMOTE
    before = st.position_actual
    b.run(0.5, {"X": DriveCommand(int(CW_ENABLE_OPERATION), 0.3), "Y": ENABLE["Y"], "Z": ENABLE["Z"]})
    # its position actual value in counts: 0.3 m/s for 0.5 s
    assert (b.rx.latest("DRIVE_X_STATUS").position_actual - before) / COUNTS_PER_M == pytest.approx(0.15, abs=0.003)


def test_watchdog_stops_an_axis_that_stops_receiving_commands(bench_factory):
    b = bench_factory()
    enable(b)
    b.run(1.0, {"X": DriveCommand(int(CW_ENABLE_OPERATION), 0.3), "Y": ENABLE["Y"], "Z": ENABLE["Z"]})
    assert b.sim.plant.s.vcx == pytest.approx(0.3, abs=0.01)
    b.run(1.0, {"Y": ENABLE["Y"], "Z": ENABLE["Z"]})  # X's commands stop (firmware gone)
    assert b.sim.drives["X"].watchdog_trips == 1
    assert abs(b.sim.plant.s.vcx) < 0.005
    assert b.sim.drives["Y"].watchdog_trips == 0
    assert not b.rx.latest("DRIVE_X_STATUS").status_word & StatusWord.OPERATION_ENABLED


def test_drive_rejects_a_command_of_the_wrong_length(bench_factory):
    """A standard drive's RPDO1 carries no CRC or counter (CAN's own CRC guards the wire):
    what it checks is the PDO's length; a frame of another length is not taken."""
    b = bench_factory()
    enable(b)
    msg = b.packer.pack("DRIVE_X_CMD", drive_pdo(DriveCommand(int(CW_ENABLE_OPERATION), 0.5), COUNTS_PER_M))
    for data in (msg.data[:-1], bytes(msg.data) + b"\0"):
        b.fw_port.send(can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False))
    b.cycle()
    b.cycle()  # (a synchronous RPDO takes effect at the SYNC after it)
    assert b.sim.nodes["X"].length_errors == 2
    assert [code for code, _ in b.sim.nodes["X"].emcy_sent] == [0x8210, 0x8220]  # too short, too long
    assert b.sim.drives["X"].target_mps == 0.0
    b.fw_port.send(msg)  # the same command well formed: taken, in m/s from its counts per second
    b.cycle()
    assert b.sim.drives["X"].target_mps == 0.0  # received, not yet at a SYNC
    b.cycle()
    assert b.sim.drives["X"].target_mps == pytest.approx(0.5)


def _window(b, start_s, end_s):
    return [(c, n, m) for c, n, m in b.log if round(start_s / 0.002) <= c < round(end_s / 0.002)]


def test_drop(bench_factory):
    b = bench_factory([{"kind": "drop", "source": "LOAD_CELL", "start_s": 0.1, "duration_s": 0.1}])
    b.run(0.4)
    ids = [m.arbitration_id for _, _, m in _window(b, 0.1, 0.2)]
    assert 0x192 not in ids and 0x190 in ids
    assert b.rx["LOAD_CELL"].health.timeouts == 1
    assert b.rx["LOAD_CELL"].valid  # back after the window


def test_delay(bench_factory):
    b = bench_factory([{"kind": "delay", "source": "CABLE_ANGLE", "start_s": 0.1, "duration_s": 0.1,
                        "delay_cycles": 10}])
    b.run(0.4)
    angle = [c for c, _, m in b.log if m.arbitration_id == 0x190]
    per_cycle = [angle.count(k) for k in range(200)]
    assert per_cycle[40:50] == [1] * 10
    assert per_cycle[50:60] == [0] * 10   # held back for 10 cycles
    assert per_cycle[60:100] == [1] * 40  # then each arrives 10 cycles late
    assert per_cycle[100:110] == [2] * 10  # after the window: the last late ones and the new ones
    assert len(angle) == 200


def test_repeat(bench_factory):
    b = bench_factory([{"kind": "repeat", "source": "ACCELEROMETER", "start_s": 0.1, "duration_s": 0.05}])
    b.run(0.3)
    assert b.rx["ACCELEROMETER"].health.repeats == 25
    assert b.rx["ACCELEROMETER"].health.counter_jumps == 1  # the node's counter went on meanwhile


def test_corrupt(bench_factory):
    b = bench_factory([{"kind": "corrupt", "source": "WINCH_SENSOR", "start_s": 0.1, "duration_s": 0.05}])
    b.run(0.3)
    assert b.rx["WINCH_SENSOR"].health.crc_errors == 25


def test_stuck(bench_factory):
    b = bench_factory([{"kind": "stuck", "source": "LOAD_CELL", "start_s": 0.1, "duration_s": 0.2}])
    b.run(0.4)
    vals = {round(b.codec.decode(b.codec.specs["LOAD_CELL"], m.data)[0].tension_N, 3)
            for c, n, m in _window(b, 0.12, 0.3) if n == "LOAD_CELL"}
    after = {round(b.codec.decode(b.codec.specs["LOAD_CELL"], m.data)[0].tension_N, 3)
             for c, n, m in _window(b, 0.32, 0.4) if n == "LOAD_CELL"}
    assert len(vals) == 1 and len(after) > 5  # frozen, then noisy again
    assert b.rx["LOAD_CELL"].health.errors() == 0  # fresh counters: only the value is stuck


def test_drift(bench_factory):
    b = bench_factory([{"kind": "drift", "source": "CABLE_ANGLE", "start_s": 0.5, "drift_per_s": 0.02}])
    b.run(2.5)
    hall = [(c, b.codec.decode(b.codec.specs["CABLE_ANGLE"], m.data)[0].theta1_hall_rad)
            for c, n, m in b.log if n == "CABLE_ANGLE"]
    early = np.mean([h for c, h in hall if c < 250])
    late = np.mean([h for c, h in hall if c > 1150])
    assert late - early == pytest.approx(0.02 * 2.0, abs=0.004)


def test_drive_fault(bench_factory):
    b = bench_factory([{"kind": "drive_fault", "source": "Y", "start_s": 0.2, "duration_s": 0.2}])
    enable(b)
    b.run(0.3, ENABLE)
    assert b.rx.latest("DRIVE_Y_STATUS").status_word & StatusWord.FAULT
    assert not b.rx.latest("DRIVE_X_STATUS").status_word & StatusWord.FAULT
    reset = {a: DriveCommand(int(CW_FAULT_RESET), 0.0) for a in "XYZ"}
    b.run(0.02, reset)  # a reset while the fault is there does nothing
    assert b.rx.latest("DRIVE_Y_STATUS").status_word & StatusWord.FAULT
    b.run(0.1, {a: DriveCommand(int(CW_SHUTDOWN), 0.0) for a in "XYZ"})
    b.run(0.02, reset)  # the fault is gone: the next reset clears it
    assert not b.rx.latest("DRIVE_Y_STATUS").status_word & StatusWord.FAULT


def test_overload(bench_factory):
    b = bench_factory([{"kind": "overload", "start_s": 0.2, "extra_mass_kg": 20.0}])
    b.run(1.0)
    t = b.rx.latest("LOAD_CELL").tension_N
    assert t == pytest.approx(65.0 * 9.81, abs=3.0)


def test_slack(bench_factory):
    b = bench_factory([{"kind": "slack", "start_s": 0.2, "duration_s": 0.3}])
    b.run(0.4)
    assert abs(b.rx.latest("LOAD_CELL").tension_N) < 3.0


def _digest(seed):
    sc = scenario.load("push_release")
    sc = scenario.from_dict({"run": {"seed": seed, "duration_s": 5.0},
                             "payload": {"cable_length_m": 1.15},
                             "pendant_events": [{"at_s": 0.8, "mode": "cooperation"}],
                             "operator": [{"kind": "hold_speed", "start_s": 2.0, "duration_s": 1.5,
                                           "speed_x_mps": 0.3}]})
    from hil_sim.experiments.common import config as commissioned  # (uncommissioned, cooperation is refused)
    ls = Lockstep(sc, commissioned())
    h = hashlib.sha256()
    sim_period = ls.sim.period

    def recording_period():
        out = sim_period()
        for m in out:
            h.update(m.arbitration_id.to_bytes(2, "little") + bytes(m.data))
        return out
    ls.sim.period = recording_period
    run = ls.run(5.0)
    for t in run.truth[::50]:
        h.update(repr(sorted(t.items())).encode())
    return h.hexdigest(), run


def test_lockstep_runs_are_bit_for_bit_repeatable():
    a, run = _digest(1)
    b, _ = _digest(1)
    c, _ = _digest(2)
    assert a == b
    assert a != c  # the seed matters: the noise is really there
    assert max(t["vx_mps"] for t in run.truth) > 0.1  # and something happened


def _pendant_run(events, seconds=1.2, truth=None, **sections):
    """A lockstep run with these pendant events (and scenario ``sections``): per period
    the firmware's mode and the simulated pendant's state (a copy), and the simulator;
    the truth's rows appended to ``truth`` when given."""
    from hil_sim.experiments import common
    ls = Lockstep(common.scenario("ready", 1.25, seconds, 3, pendant_events=events, **sections), common.config())
    modes, pendant = [], []
    for _ in range(round(seconds / PERIOD_S)):
        modes.append(ls.step().status.mode)
        pendant.append(dataclasses.replace(ls.sim.pendant))
        if truth is not None:
            truth.append({**ls.sim.truth(), "x_faulted": ls.sim.drives["X"].injected_fault})
    return modes, pendant, ls.sim


@pytest.mark.parametrize("when_ready", [False, True])
def test_an_operator_who_waits_for_the_ready_lamp_presses_once_the_firmware_is_idle(when_ready):
    """A cooperation press at 0.1 s, while the firmware is still starting up (its homing
    takes 0.5 s): ignored, as a press in STARTUP is; with ``when_ready`` the simulated
    operator waits for the firmware's FW_STATUS to say IDLE, and the press takes. (The HIL
    scenarios press so: a start-up slowed by a loaded machine must not lose the press.)"""
    from drivers.frames import FirmwareMode
    modes, _, sim = _pendant_run([{"at_s": 0.1, "mode": "cooperation", "when_ready": when_ready},
                                  {"at_s": 0.2, "fault_reset": "on"}])
    assert modes[int(0.3 / 0.002)] == FirmwareMode.STARTUP
    if when_ready:
        assert modes[-1] == FirmwareMode.COOPERATION
        entered = modes.index(FirmwareMode.COOPERATION) * 0.002
        idle = modes.index(FirmwareMode.IDLE) * 0.002
        assert 0.0 < entered - idle <= 0.12  # the next FW_STATUS (10 Hz) after IDLE
        assert sim.pendant.fault_reset  # the events after it waited with it, then came
    else:
        assert modes[-1] == FirmwareMode.IDLE and sim.pendant.fault_reset


def test_the_events_after_a_press_that_waited_for_the_ready_lamp_keep_their_spacing():
    """(helper-17's) a dead-man released 0.1 s after a press that waited for IDLE, and
    taken again 0.1 s later: the release still happens, 0.1 s after the press (squashed
    into one period with it, the firmware never saw it and cooperation went on)."""
    from drivers.frames import FirmwareMode, ModeRequest
    modes, pendant, _ = _pendant_run([{"at_s": 0.1, "mode": "cooperation", "when_ready": True},
                                      {"at_s": 0.2, "deadman": "off"}, {"at_s": 0.3, "deadman": "on"}])
    deadman = [p.deadman for p in pendant]
    pressed = [p.mode == ModeRequest.COOPERATION for p in pendant].index(True)
    assert FirmwareMode.COOPERATION in modes[pressed:pressed + 60]  # (the next pendant frame's)
    released = deadman.index(False)
    assert 0.08 <= (released - pressed) * 0.002 <= 0.12
    assert 0.09 <= deadman.count(False) * 0.002 <= 0.11
    assert FirmwareMode.COOPERATION not in modes[released + 30:]  # released: it left cooperation


def test_the_operators_actions_and_the_faults_wait_with_a_press_that_waited_for_the_ready_lamp():
    """A press scripted at 0.1 s waits for IDLE (0.5 s or so of start-up); the push
    scripted 0.3 s and a drive fault 0.5 s after it come that long after the press, not
    at their written times (ci45: a push at its written time, under way when a slowed
    start-up's press came, kept the intent law from starting, and the drive fault came
    in IDLE). Without the wait nothing is shifted."""
    from drivers.frames import FirmwareMode, ModeRequest
    sections = {"operator": [{"kind": "steady", "start_s": 0.4, "duration_s": 0.3, "force_x_N": 12.0}],
                "faults": [{"kind": "drive_fault", "source": "X", "start_s": 0.6, "duration_s": 0.2}]}
    for when_ready in (True, False):
        truth = []
        modes, pendant, sim = _pendant_run([{"at_s": 0.1, "mode": "cooperation", "when_ready": when_ready}],
                                           seconds=1.6, truth=truth, **sections)
        pressed = [p.mode == ModeRequest.COOPERATION for p in pendant].index(True)
        pushed = next(k for k, r in enumerate(truth) if r["force_x_N"] != 0.0)
        faulted = next(k for k, r in enumerate(truth) if r["x_faulted"])
        waited = truth[-1]["t_s"] - truth[-1]["script_t_s"]
        if when_ready:
            assert 0.25 < pressed * PERIOD_S - 0.1 < 0.6, pressed  # it waited for the start-up
            assert waited == pytest.approx(pressed * PERIOD_S - 0.1, abs=3 * PERIOD_S)
            assert (pushed - pressed) * PERIOD_S == pytest.approx(0.3, abs=3 * PERIOD_S)
            assert (faulted - pressed) * PERIOD_S == pytest.approx(0.5, abs=3 * PERIOD_S)
            assert FirmwareMode.COOPERATION in modes  # the press took: nobody pushing yet
        else:
            assert waited == 0.0 and pushed * PERIOD_S == pytest.approx(0.4, abs=2 * PERIOD_S)
            assert faulted * PERIOD_S == pytest.approx(0.6, abs=2 * PERIOD_S)
            assert FirmwareMode.COOPERATION not in modes  # pressed in STARTUP: ignored
        # the push lasts its 0.3 s wherever it falls
        assert sum(r["force_x_N"] != 0.0 for r in truth) * PERIOD_S == pytest.approx(0.3, abs=2 * PERIOD_S)



def test_the_bench_reads_how_late_the_script_runs_from_the_simulators_last_word():
    """run_pair counts its kill times on the script: from the simulator's last SCRIPT_LATE
    line (0 before any, or when the line is cut)."""
    from hil_sim.bench import _script_late_s
    from hil_sim.runner import FIRST_SYNC, SCRIPT_LATE
    assert _script_late_s(f"{FIRST_SYNC}\n") == 0.0
    assert _script_late_s(f"{FIRST_SYNC}\n{SCRIPT_LATE} 0.840 s\n") == 0.84
    assert _script_late_s(f"{SCRIPT_LATE} 0.840 s\n{SCRIPT_LATE} 1.250 s\n") == 1.25
    assert _script_late_s(f"{SCRIPT_LATE}") == 0.0


@pytest.mark.parametrize("start_s,duration_s", [(0.1, 0.1), (0.0, 0.3)])
def test_while_the_operator_waits_nothing_scripted_acts_so_the_firmware_can_get_ready(start_s, duration_s):
    """(helper-19's) a drive fault written at the press's time, or spanning it, acted all
    through the wait (the clock held inside its window), kept the firmware from IDLE, and the
    script held for ever; a push so lasted the whole wait. While he waits his hands are off
    and the faults pause: the firmware gets ready, he presses, and each lasts its written
    time, the part after the press's time coming after the press."""
    from drivers.frames import FirmwareMode, ModeRequest
    sections = {"operator": [{"kind": "steady", "start_s": start_s, "duration_s": duration_s, "force_x_N": 12.0}]}
    if start_s >= 0.1:  # (one written before the press comes before it: a drive fault in STARTUP is a FAULT)
        sections["faults"] = [{"kind": "drive_fault", "source": "X", "start_s": start_s, "duration_s": duration_s}]
    truth = []
    modes, pendant, sim = _pendant_run([{"at_s": 0.1, "mode": "cooperation", "when_ready": True}],
                                       seconds=1.5, truth=truth, **sections)
    pressed = [p.mode == ModeRequest.COOPERATION for p in pendant].index(True)
    assert pressed * PERIOD_S < 0.7  # the firmware got ready and he pressed
    assert FirmwareMode.IDLE in modes
    for key in ("force_x_N", "x_faulted") if "faults" in sections else ("force_x_N",):
        acting = [k for k, r in enumerate(truth) if r[key]]
        # its written length, no more: the wait is not in it
        assert len(acting) * PERIOD_S == pytest.approx(duration_s, abs=2 * PERIOD_S), key
        # before the press's written time, or after the press: never in between
        assert all(k <= round(0.1 / PERIOD_S) or k >= pressed - 1 for k in acting), key
    # while he waited: nothing
    assert not any(r["force_x_N"] or r["x_faulted"] for r in truth[int(0.12 / PERIOD_S):pressed - 1])


def test_an_operator_whose_ready_lamp_never_comes_presses_anyway_after_the_give_up_time(monkeypatch):
    """(helper-19's) a when_ready press while the firmware is in cooperation waited for
    ever, and the rest of the script with it. He waits WHEN_READY_GIVE_UP_S, then presses
    anyway (the simulator records it), and the script goes on that much later."""
    import hil_sim.sim as simmod
    monkeypatch.setattr(simmod, "WHEN_READY_GIVE_UP_S", 0.5)
    truth = []
    _, pendant, sim = _pendant_run([{"at_s": 0.1, "mode": "cooperation", "when_ready": True},
                                    {"at_s": 0.2, "float_on": "on", "when_ready": True}],
                                   seconds=2.0, truth=truth)
    floated = [p.float_on for p in pendant].index(True)
    pressed = [p.mode != 0 for p in pendant].index(True)
    assert sim.gave_up == [0.2]
    assert (floated - pressed) * PERIOD_S == pytest.approx(0.1 + 0.5, abs=3 * PERIOD_S)
    assert not sim.script_waiting


def test_an_event_due_while_the_firmware_is_idle_already_makes_the_script_no_later():
    """(helper-19's) a when_ready event at 0.8001 s with the firmware IDLE shifted the clock
    by the period's rounding (1.9 ms) though he never waited."""
    truth = []
    _pendant_run([{"at_s": 0.8001, "mode": "cooperation", "when_ready": True}], seconds=1.0, truth=truth)
    assert truth[-1]["t_s"] == truth[-1]["script_t_s"]


# -- the real-time simulator's physics, locked to the SYNCs ----------------------------------

ANSWER_S = 300e-6  # a SYNC's answers take about this long to go out


def _physics_times(sync_times, until_s):
    """When the real-time loop's physics periods run, for SYNCs arriving at
    ``sync_times`` (its rule: its own clock, re-phased after each answer)."""
    from hil_sim.runner import _locked_to_sync
    syncs = list(sync_times)
    now = syncs.pop(0) + ANSWER_S
    deadline, runs = now + PERIOD_S, []
    while now < until_s:
        if syncs and syncs[0] <= deadline:
            now = syncs.pop(0) + ANSWER_S  # a SYNC waiting is answered first
            deadline = _locked_to_sync(deadline, now)
        else:
            now = max(now, deadline)
            runs.append(now)
            deadline += PERIOD_S
    return runs


@pytest.mark.parametrize("late_s", [0.0, 0.3e-3, 0.7e-3, 1.2e-3, 1.9e-3])
def test_the_physics_runs_just_after_each_answer_and_never_loses_or_repeats_a_period(late_s):
    """One SYNC in 7 late by a fraction of a period: the physics moves with the SYNCs
    instead of staying where a late one met it, so the SYNCs after it find the physics
    idle (at its own phase it had held every answer there for a physics step, and made
    the firmware later still). In the long run the plant runs one period per period."""
    rng = random.Random(3)
    syncs = [k * PERIOD_S + rng.uniform(0, 50e-6) + (late_s if k % 7 == 3 else 0.0) for k in range(2000)]
    runs = _physics_times(syncs, syncs[-1])
    assert abs(len(runs) - (len(syncs) - 1)) <= 1
    for k, s in enumerate(syncs[:-1]):
        if k > 3 and k % 7 in (5, 6, 0):  # two periods and more after a late one
            met = [r - s for r in runs if -150e-6 < r - s < ANSWER_S - 1e-9]
            assert not met, (k, met)
            assert any(abs(r - s - ANSWER_S) < 1e-9 for r in runs), k  # the period right after its answer


def test_without_syncs_the_physics_keeps_its_own_clock():
    runs = _physics_times([0.0], 0.1)
    assert len(runs) == round((0.1 - ANSWER_S) / PERIOD_S)
    assert runs[:2] == pytest.approx([ANSWER_S + PERIOD_S, ANSWER_S + 2 * PERIOD_S])
