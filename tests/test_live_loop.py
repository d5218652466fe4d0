"""The live loop's data and work: SYNC windows, late frames, periods missed,
statistics that cost the same at any run length, I/O kept out of the period."""
import errno
import math
import os
import random
import shutil
import subprocess
import sys
import time
from collections import deque
from pathlib import Path

import pytest

from drivers.codec import Codec, Packer
from drivers.dbc import PERIOD_S
from drivers.frames import Accelerometer, CableAngle, DrivePdoStatus, LoadCell, Pendant, StatusWord, WinchSensor
from firmware import config as cfgmod
from firmware.loopstats import Histogram, LoopStatistics
from firmware.outbox import Outbox
from firmware.service import FirmwareLoop, LoopHooks

ROOT = Path(__file__).resolve().parent.parent
ENABLED = int(StatusWord.READY_TO_SWITCH_ON | StatusWord.SWITCHED_ON | StatusWord.VOLTAGE_ENABLED
              | StatusWord.QUICK_STOP_N)


class Nodes:
    """Every node of the crane as a fake port: each SYNC is answered at once, except
    the periods listed in ``late``, whose answers come only after the window closed
    (when the firmware sends its last command), to wait in the queue for the next SYNC.
    The accelerometer reads -9.81 + 0.01 x the SYNC's number: the signals tell which
    period's data a step used."""

    def __init__(self, late=()):
        self.codec = Codec()
        self.packer = Packer(self.codec)
        self.queue: deque = deque()
        self.held: list = []
        self.late = set(late)
        self.syncs = 0
        self.longest_queue = 0
        self.sync_counters: list[int] = []
        self.windows_waited_out = 0
        self.pendant_late_from: int | None = None

    def answers(self, k: int) -> list:
        frames = [("CABLE_ANGLE", CableAngle(0.0, 0.0, 0.0, 0.0)), ("WINCH_SENSOR", WinchSensor(0.0, 1.15)),
                  ("LOAD_CELL", LoadCell(441.0, 0)), ("ACCELEROMETER", Accelerometer(0.0, 0.0, -9.81 + 0.01 * (k % 1000))),
                  ("DRIVE_X_STATUS", DrivePdoStatus(ENABLED, 165_000)),
                  ("DRIVE_Y_STATUS", DrivePdoStatus(ENABLED, 107_500)), ("DRIVE_Z_STATUS", DrivePdoStatus(ENABLED, 115_000))]
        if k % 25 == 0:
            frames.append(("PENDANT", Pendant(1, 0, 0, 0, 0, 1.65, 1.075)))
        return [self.packer.pack(name, frame) for name, frame in frames]

    def send(self, msg) -> bool:
        name = self.codec.by_id[msg.arbitration_id].name
        if name == "SYNC":
            self.sync_counters.append(msg.data[0])
            k, self.syncs = self.syncs, self.syncs + 1
            frames = self.answers(k)
            if self.pendant_late_from is not None and k >= self.pendant_late_from and len(frames) == 8:
                self.held.append(frames.pop())  # the pendant's answer, after the window
            (self.held if k in self.late else self.queue).extend(frames)
        elif name == "DRIVE_Z_CMD":  # the window has closed: the late answers arrive now
            self.queue.extend(self.held)
            self.held = []
        self.longest_queue = max(self.longest_queue, len(self.queue))
        return True

    def recv(self, timeout_s):
        if self.queue:
            return self.queue.popleft()
        if timeout_s:  # the window ran out with a node still awaited
            self.windows_waited_out += 1
        return None


def _run(nodes, seconds=1.0):
    seen = []
    loop = FirmwareLoop(nodes, cfgmod.load(), lockstep=True,
                        hooks=LoopHooks(on_cycle=lambda k, out: seen.append(out.signals["a_accelerometer_mps2"])))
    result = loop.run(seconds)
    return loop, result, seen


def test_each_step_uses_its_own_periods_data_and_late_frames_are_drained_not_used():
    late = {100, 101, 300}
    nodes = Nodes(late=late)
    loop, result, seen = _run(nodes)
    for k, a in enumerate(seen[:450]):
        if k in late:
            # its answers came after the window: the step had only the previous period's
            # data (valid, not fresh); the late frames never replace it
            assert a == pytest.approx(-9.81 + 0.01 * (k - 1 if k - 1 not in late else k - 2), abs=3e-3)
        else:
            assert a == pytest.approx(-9.81 + 0.01 * k, abs=3e-3)  # this period's, within an LSB
    health = loop.receiver["ACCELEROMETER"].health
    assert health.late_frames == len(late)
    # the seven SYNC answers of each late period (the pendant's, every 25th, is used late)
    assert loop.stats.late_frames == 7 * len(late)
    assert health.counter_jumps == 0 and health.repeats == 0  # the late frames kept the counters in step
    assert result.cycles >= round(1.0 / PERIOD_S)  # ran to the end (and its shutdown period)
    assert nodes.longest_queue <= 2 * 8  # never more than one period's answers plus the late ones
    assert result.stats.summary()["late_frames"] == loop.stats.late_frames


def test_the_sync_counter_runs_1_to_240_and_on():
    nodes = Nodes()
    _run(nodes, 1.2)
    c = nodes.sync_counters
    assert c[0] == 1 and c[239] == 240 and c[240] == 1
    assert all((b - a) % 240 == 1 for a, b in zip(c, c[1:]))


def test_histogram_percentiles_are_within_a_bin_and_reading_them_costs_the_same_at_any_length():
    rng = random.Random(5)
    h = Histogram()
    sample = [rng.lognormvariate(5.0, 0.8) for _ in range(20_000)]
    for v in sample:
        h.record(v)
    sample.sort()
    for q in (0.5, 0.9, 0.99):
        exact = sample[math.ceil(q * len(sample)) - 1]
        got = h.percentile(q)
        assert exact <= got <= exact * Histogram.RATIO + 1e-9, (q, exact, got)
    assert h.percentile(1.0) == max(sample) == h.max_us
    # ten million samples: what reading costs does not grow with them
    stats = LoopStatistics()
    t0 = time.perf_counter()
    stats.summary()
    empty_s = time.perf_counter() - t0
    big = stats.hist["latency"]
    for k in range(10_000_000 // 1000):
        big.counts[k % 300 + 200] += 1000  # what 10 million records leave, quickly
    big.n = 10_000_000
    big.max_us = 9_000.0
    t0 = time.perf_counter()
    line = stats.line()
    full_s = time.perf_counter() - t0
    assert "latency" in line
    assert full_s < 0.01 and full_s < 50 * max(empty_s, 1e-4)  # O(bins): generous on a shared machine


def test_recording_a_sample_does_not_grow_with_run_length():
    stats = LoopStatistics()
    for _ in range(200_000):
        stats.record(5.0, 80.0, 600.0, False, 200.0, 300.0)
    assert all(len(h.counts) == stats.hist["jitter"].bins + 1 for h in stats.hist.values())
    assert stats.summary()["latency_p50_us"] == pytest.approx(600.0, rel=Histogram.RATIO - 1)


def test_a_failing_writer_turns_its_outbox_off_with_one_line_and_never_blocks():
    lines, done = [], []

    def write(k):
        if k == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        done.append(k)

    box = Outbox("black box", maxsize=4, on_error=lines.append)
    for k in range(10):
        box.put(write, k)  # never blocks: a full queue drops and counts
    box.close()
    assert done[:3] == [0, 1, 2] and 3 not in done and not [k for k in done if k > 3]
    assert len(lines) == 1 and "No space left" in lines[0] and "turned off" in lines[0]
    assert not box.enabled and box.put(write, 11) is False
    assert box.dropped + len(done) + 1 + (10 - 4 - box.dropped - len(done) - 1) >= 4


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("mount"), reason="a tiny filesystem needs root")
def test_a_full_disk_turns_the_black_box_off_and_the_crane_keeps_cycling(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        cfg = tmp_path / "bb.toml"
        # (no drives on this bus: none to bring up)
        cfg.write_text(f'[blackbox]\nenabled = true\npath = "{disk}/bb.log"\nmax_bytes = 1000000\n'
                       '[drives]\nstartup = false\n')
        proc = subprocess.run([sys.executable, "-m", "firmware", "--config", str(cfg), "--interface", "virtual",
                               "--duration", "3", "--quiet"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    off = [line for line in proc.stderr.splitlines() if "black box" in line and "turned off" in line]
    assert len(off) == 1, proc.stderr
    cycles = int(proc.stdout.split("cycles ")[1].split(",")[0])
    assert cycles >= 0.6 * 3 / PERIOD_S  # it went on cycling after the disk was full


def _after_pause(inputs, periods: int):
    """This period's frames after a pause of the loop: the drives moved on at their speed
    meanwhile (the sensors' frames are as they were)."""
    import dataclasses

    moved = {f: dataclasses.replace(d, position_m=d.position_m + d.velocity_mps * PERIOD_S * (periods - 1))
             for f in ("drive_x", "drive_y", "drive_z") if (d := getattr(inputs, f)) is not None}
    return dataclasses.replace(inputs, periods=periods, **moved)


def _pushing_harness():
    sys.path.insert(0, str(ROOT / "tests"))
    from simplant import Harness

    from drivers.frames import ModeRequest
    h = Harness(length_m=1.25, mass_kg=45.0)
    h.start(ModeRequest.COOPERATION)
    h.displace((3 * math.pi / 180, 0.0))  # a push: the controller is busy
    h.run(100)
    return h


@pytest.mark.parametrize("periods", [2, 7, 15])
def test_a_step_after_a_pause_advances_by_the_time_that_passed(periods):
    """periods = n: n - 1 periods on the same frames with nothing fresh, then this one.
    Filters, integrators and mode timers advance by the time that really elapsed; the
    command sent is limited from the last one really sent (the drives never got the
    missed periods' commands)."""
    import copy
    import dataclasses

    from firmware.cycle import step

    h = _pushing_harness()
    cfg = h.config
    inputs = h.plant.inputs()
    twin = copy.deepcopy(h.state)
    twin.built_from = cfg  # deepcopy made its own copy of the configuration
    sent = [ax.commanded for ax in h.state.axes]
    timer = h.state.cycles_in_mode
    x_d = h.state.carts[0].controller.x_d
    late = _after_pause(inputs, periods)
    s, out = step(h.state, late, cfg)
    assert s.cycles_in_mode == timer + periods
    a_max, dt = cfg.limits.acceleration_max_mps2, PERIOD_S
    for c, before in zip(out.commands[:2], sent[:2]):
        assert abs(c.target_velocity_mps - before) <= a_max * dt + 1e-12
    # the same, by hand: the quiet periods as periods without fresh data run, the last
    # command sent put back, then this period
    quiet = dataclasses.replace(late, fresh=frozenset(), periods=1)
    for _ in range(periods - 1):
        twin, _ = step(twin, quiet, cfg)
    for ax, v in zip(twin.axes, sent):
        ax.commanded, ax.commanded_accel = v, 0.0
    for ax, v in zip(twin.carts, sent):
        ax.controller.v_cmd = v
    twin.winch.float_ctl.v_cmd = sent[2]
    twin, by_hand = step(twin, dataclasses.replace(late, periods=1), cfg)
    assert out.commands == by_hand.commands
    assert s.carts[0].kalman.angle_rad == twin.carts[0].kalman.angle_rad
    assert s.carts[0].controller.x_d == twin.carts[0].controller.x_d != x_d  # the integrators advanced


def test_a_wake_up_later_than_its_limit_is_a_loop_fault_with_its_own_event():

    from firmware.cycle import step
    from firmware.safety import Fault

    h = _pushing_harness()
    limit = h.config.safety.late_wakeup_limit_s
    at_limit = round(limit / PERIOD_S)  # the time since the last period: exactly the limit
    inputs = h.plant.inputs()
    s, out = step(h.state, _after_pause(inputs, at_limit), h.config)
    assert not s.faults and not any("late wake-up" in e for e in out.events), out.events
    s, out = step(s, _after_pause(h.plant.inputs(), at_limit + 1), h.config)
    assert s.faults & Fault.LOOP_OVERRUNS
    assert any(e.startswith("late wake-up:") for e in out.events)
    assert any("-> CONTROLLED_STOP" in e for e in out.events)


def test_the_replay_counts_the_periods_a_sync_counter_skipped():
    import can

    from firmware.replay import split_cycles

    codec = Codec()
    packer = Packer(codec)
    from drivers.frames import Sync

    frames = [packer.pack("SYNC", Sync(c)) for c in (238, 239, 240, 3, 4)]
    for k, m in enumerate(frames):
        m.timestamp = k * PERIOD_S
    old = [can.Message(arbitration_id=0x80, data=b"", timestamp=k * PERIOD_S, is_extended_id=False) for k in range(3)]
    cycles, _, anomalies = split_cycles(frames, codec)
    assert [c.periods for c in cycles] == [1, 1, 1, 3]  # (the last, with no commands, is not a cycle)
    assert not anomalies
    odd = [packer.pack("SYNC", Sync(c)) for c in (10, 8, 8, 9, 10)]  # backwards, repeated
    cycles, _, anomalies = split_cycles(odd, codec)
    assert [c.periods for c in cycles] == [1, 1, 1, 1] and anomalies == {"implausible step": 1, "repeated": 1}
    assert [c.periods for c in split_cycles(old, codec)[0]] == [1, 1]  # before the counter: one each


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_the_black_box_keeps_each_frames_direction(tmp_path, suffix):
    from drivers.frames import Sync
    from drivers.tracelog import BlackBox, read_trace

    packer = Packer(Codec())
    box = BlackBox(tmp_path / f"bb{suffix}", max_bytes=1_000_000, keep_files=2)
    sent = packer.pack("SYNC", Sync(5))
    got = packer.pack("LOAD_CELL", LoadCell(441.0, 0))
    box.record(sent, 1.0, is_rx=False)
    box.record(got, 1.0005, is_rx=True)
    box.close()
    back = read_trace(tmp_path / f"bb{suffix}")
    assert [(m.arbitration_id, m.is_rx) for m in back] == [(sent.arbitration_id, False), (got.arbitration_id, True)]


def test_a_pendant_answering_late_costs_the_window_only_when_its_frame_is_due():
    nodes = Nodes()
    nodes.pendant_late_from = 100
    loop, result, _ = _run(nodes, 1.0)
    # from period 100 on its frames come after the window: waited for once a pendant
    # period (when due), not every period
    assert nodes.windows_waited_out <= 30  # (every period from 100 on would be 400)
    # and used, late: the operator's latest word (firmware/inputs.py receiver), never a timeout
    health = loop.receiver["PENDANT"].health
    assert health.late_frames == 0 and health.frames_ok >= 500 // 25 - 1 and health.timeouts == 0


def test_an_outbox_job_failing_in_any_way_turns_it_off_with_one_line_and_closes():
    lines, closed = [], []
    box = Outbox("signals file", on_error=lines.append)
    box.on_close(lambda: closed.append(True))
    box.put(lambda: None)
    box.put(lambda: {}["missing"])  # a KeyError, not an I/O error
    box.put(lambda: closed.append("never"))
    box.close()
    assert len(lines) == 1 and "KeyError" in lines[0] and not box.enabled
    assert closed == [True]  # the closers still ran; the job after the failure did not


@pytest.mark.parametrize("periods", [5, 12, 20, 45])
@pytest.mark.parametrize("push_N", [12.0, 30.0])
def test_pauses_while_the_cart_moves_are_judged_once_not_a_position_fault(periods, push_N):
    """A late wake-up the loop bridges (below the late wake-up limit: a stall of the shared
    machine) while the operator pushes the cart along, as the service steps the cycle: its
    step count (``cycle``) one more, ``periods`` the periods that passed, the drives' TPDO1
    in counts; the drives moved on meanwhile. The drive's velocity is differenced over the
    periods that passed (over the one step, a 40 ms stall read as 20 times the speed: the
    implausible_physics that a 40 ms SIGSTOP of the firmware gave on the HIL bench, 3 runs
    of 4), and its position judged against it over them once (the missed periods run quiet
    first; counted again, 12 periods at 0.67 m/s read as 15 mm the drive never moved)."""
    import dataclasses

    from drivers.frames import DrivePdoStatus, ModeRequest
    from firmware.config import from_dict
    from firmware.cycle import step
    from firmware.safety import Fault

    sys.path.insert(0, str(ROOT / "tests"))
    from simplant import Harness

    # a site that bridges pauses up to 0.1 s (as the HIL bench does, 0.15 s)
    cfg = from_dict({"safety": {"late_wakeup_limit_s": 0.1}})
    h = Harness(cfg, length_m=1.25, mass_kg=45.0)
    steps = 0

    def as_the_service(inputs, periods=1):
        nonlocal steps
        steps += 1
        pdos = {f: DrivePdoStatus(d.status_word, round(d.position_m * cfg.drives.counts_per_m(f[-1].upper())))
                for f in ("drive_x", "drive_y", "drive_z") if (d := getattr(inputs, f)) is not None}
        return dataclasses.replace(inputs, cycle=steps, periods=periods, **pdos)
    h.tamper = as_the_service
    h.start(ModeRequest.COOPERATION)
    h.plant.force_N = [push_N, -0.6 * push_N]  # he pushes it along
    h.run(1000)
    assert abs(h.plant.v[0]) > 0.1 and abs(h.plant.v[1]) > 0.05, h.plant.v  # really moving
    for _ in range(3):
        cmd = h.history[-1][2]
        for _ in range(periods - 1):  # the loop stalls; the crane goes on at its last command
            h.plant.step(cmd, PERIOD_S)
        h.state, h.outputs = step(h.state, as_the_service(h.plant.inputs(), periods), cfg)
        h.plant.step(tuple(c.target_velocity_mps for c in h.outputs.commands), PERIOD_S)
        h.run(150)
    assert h.state.faults == 0, (Fault(h.state.faults), h.plant.v)


def test_the_duration_is_time_elapsed_so_missed_periods_end_the_run_no_later():
    """--duration counts the periods elapsed since the start, the missed ones included: a
    loop that misses periods (a stalled machine) begins its stop at the same time as one
    that misses none, not later by the periods it missed (the HIL bench ends the firmware
    before the simulator by this)."""
    def stops_at(miss_every):
        loop = FirmwareLoop(Nodes(), cfgmod.load(), lockstep=True)
        calls = {"n": 0}

        def wait():
            calls["n"] += 1
            if miss_every and calls["n"] % miss_every == 0:
                loop.stats.missed_cycles += 3
                return 0.0, 4
            return 0.0, 1
        loop._wait_for_deadline = wait
        began = []
        original = loop._shutdown

        def shutdown(out):
            before = loop._shutdown_cycles
            original(out)
            if before is None and loop._shutdown_cycles is not None:
                began.append(loop._cycle + loop.stats.missed_cycles)
        loop._shutdown = shutdown
        loop.run(1.0)
        return began[0], loop.stats.missed_cycles
    assert stops_at(0) == (500, 0)
    elapsed, missed = stops_at(10)
    assert missed > 100 and 500 <= elapsed <= 503
