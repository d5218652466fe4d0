"""HIL: firmware and simulator as two processes over a real bus.

In real time over udp_multicast in a loopback-only namespace (every case), and
in lockstep over SocketCAN on a real vcan0 inside user-mode Linux (the cases
that mean something in lockstep: killing the firmware stops the lockstep
simulator's clock with it, so its watchdog case is real time only). On CI both
must really run.
"""
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import early, must_run_on_ci, register_early, wait_for_early_batches

from drivers import netns, uml
from drivers.bus import UDP_MULTICAST_GROUP
from drivers.codec import Codec
from drivers.dbc import PERIOD_S
from drivers.tracelog import read_trace
from firmware.config import load as load_config
from firmware.outputs import command_of_pdo
from hil_sim.invariants import intent_of_record

HERE = Path(__file__).resolve().parent
BATCH = HERE / "hil_batch.py"
CONFIG = load_config(HERE / "data" / "hil_firmware.toml")
DEG = math.pi / 180
REALTIME_CASES = ["coop", "float", "kill_firmware", "silent", "crc", "disagree", "overload", "slack",
                  "reboot", "drive_faults", "wrong_drive", "no_csv", "kill_sim"]
LOCKSTEP_CASES = ["coop", "float", "silent", "crc", "reboot", "drive_faults", "wrong_drive", "no_csv", "kill_sim"]


def _lockstep_batch(out: Path, on_start=None):
    """The lockstep cases inside user-mode Linux (None when it is not available here)."""
    if not uml.available()[0]:
        return None
    return uml.run([sys.executable, str(BATCH), "--interface", "socketcan", "--channel", "vcan0",
                    "--clock", "lockstep", "--out", str(out), "--cases", ",".join(LOCKSTEP_CASES)],
                   timeout_s=900, on_start=on_start)


# lockstep is deterministic, so it needs no quiet machine: its batch (about six minutes) starts
# at the end of collection and runs on the second core beside the rest of the suite, or under
# make test before the first pass, beside it (tests/early.py; this pass finds it in CRANE_EARLY_DIR)
register_early("hil-lockstep", "tests/test_hil.py::test_lockstep_over_socketcan_in_uml", _lockstep_batch)


@pytest.fixture(scope="module")
def realtime_runs(tmp_path_factory):
    ok, why = netns.available()
    must_run_on_ci(ok, why)
    wait_for_early_batches(900)  # the real-time processes get the cores to themselves
    out = tmp_path_factory.mktemp("hil-realtime")
    with netns.namespace("crane-hil") as ns:
        proc = subprocess.run(netns.exec_argv(ns, [sys.executable, str(BATCH), "--interface", "udp_multicast",
                                                   "--channel", UDP_MULTICAST_GROUP, "--clock", "realtime",
                                                   "--out", str(out), "--cases", ",".join(REALTIME_CASES)]),
                              capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    ok, why = uml.available()
    must_run_on_ci(ok, why)
    done = early("hil-lockstep", 900)
    if done is None:  # (not started at collection: run it now)
        out = tmp_path_factory.mktemp("hil-lockstep")
        done = out, _lockstep_batch(out)
    out, result = done
    assert result.returncode == 0, result.stdout + result.stderr + result.console[-2000:]
    return out


class Record:
    def __init__(self, folder: Path):
        self.folder = folder
        with open(folder / "truth.csv", newline="") as fh:
            self.truth = [{k: (float(v) if k[:5] != "drive" else v) for k, v in r.items()}
                          for r in csv.DictReader(fh)]
        self.firmware_out = (folder / "firmware.out").read_text()
        with open(folder / "signals.csv", newline="") as fh:
            self.signals = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
        self.summary = json.loads((folder.parent / "summary.json").read_text())[folder.name]
        codec = Codec()
        self.commands = {a: [] for a in "XYZ"}
        self.status = []
        for msg in read_trace(folder / "frames.log"):
            spec = codec.by_id.get(msg.arbitration_id)
            if spec is None:
                continue
            if spec.name.endswith("_CMD"):  # a drive's RPDO1, in SI with the site's counts per metre
                axis = spec.name[6]
                pdo = codec.decode(spec, msg.data)[0]
                self.commands[axis].append((msg.timestamp, command_of_pdo(pdo, CONFIG.drives.counts_per_m(axis))))
            elif spec.name == "FW_STATUS":
                self.status.append((msg.timestamp, codec.decode(spec, msg.data)[0]))

    def events(self):
        return [line for line in self.firmware_out.splitlines() if "fault:" in line or "mode:" in line]

    def column(self, name, t0=0.0, t1=1e9):
        """A column of the simulator's truth; ``script_t_s`` is the scenario's clock (the
        physics' time less what the operator waited for the ready lamp): the checks of
        what was scripted at a time use it, so a slowed start-up delays both alike."""
        return [r[name] for r in self.truth if t0 <= r["t_s"] < t1]


def _commands_within_limits(rec: Record):
    lim = CONFIG.limits
    caps = {"X": (lim.velocity_max_mps, lim.acceleration_max_mps2),
            "Y": (lim.velocity_max_mps, lim.acceleration_max_mps2),
            "Z": (lim.winch_velocity_max_mps, lim.winch_acceleration_max_mps2)}
    for axis, cmds in rec.commands.items():
        v_max, a_max = caps[axis]
        assert cmds, f"no {axis} commands recorded"
        for _, c in cmds:
            assert abs(c.target_velocity_mps) <= v_max + 1e-4
        for (ta, a), (tb, b) in zip(cmds, cmds[1:]):
            # one command a period; after a late wake-up the periods missed count (the cycle
            # advanced by the time that passed); 2e-4 leaves room for the wire's resolution
            elapsed = max(PERIOD_S, tb - ta + PERIOD_S / 2)
            assert abs(b.target_velocity_mps - a.target_velocity_mps) <= a_max * elapsed + 2e-4, axis


def _no_motion_without_intent(rec: Record):
    """SPEC 14.1 on the two-process run, as on every lockstep run in one process (the
    shared checker's intent, on the simulator's truth and the firmware's modes)."""
    found = intent_of_record(rec.truth, [(r["t_s"], r["mode"]) for r in rec.signals])
    assert not found, found[:5]


def _stopped_under_control(rec: Record, fault: str, first: tuple[str, ...] = ()):
    """``fault`` raised, and the stop it (or one of ``first``, which may see the same
    failure sooner) started ran to rest under control."""
    ev = rec.events()
    assert any("fault: " in e and fault in e for e in ev), rec.firmware_out
    i = next(k for k, e in enumerate(ev) if "fault: " in e and any(f in e for f in (fault, *first)))
    assert any("-> CONTROLLED_STOP" in e for e in ev[i:i + 3]), rec.firmware_out
    assert any("CONTROLLED_STOP -> FAULT" in e for e in ev[i:]), rec.firmware_out
    for axis in "XYZ":
        assert rec.commands[axis][-1][1].target_velocity_mps == 0.0
    assert abs(rec.truth[-1]["vx_mps"]) < 0.01 and abs(rec.truth[-1]["vy_mps"]) < 0.01


def check_coop(rec: Record):
    th = [abs(v) for v in rec.column("theta1_rad")]
    t = rec.column("script_t_s")
    release = 2.2  # the operator lets go (scenario hil_coop)
    assert max(rec.column("vx_mps")) > 0.15  # the crane followed the push
    above = [tt for tt, a in zip(t, th) if a > 0.25 * DEG]
    settle = above[-1] - release
    # the law by intent: the payload brought to rest after the release at the pace the
    # pendulum allows (2.3-2.8 s measured in lockstep); two-sided. 4.5 s: in real time beside
    # the UML batch the loop has missed a fifth of its periods (635 of 3400) and settled in 4.0 s
    assert 0.5 < settle <= 4.5, settle
    # and it does not walk back
    x = rec.column("x_m")
    after = [xx for tt, xx in zip(t, x) if tt >= release]
    assert max(after) - after[-1] <= 0.005, (max(after), after[-1])
    assert "faults: none" in rec.firmware_out


def check_float(rec: Record):
    pz = rec.column("pz_m")
    t = rec.column("script_t_s")
    z0 = pz[0]
    top = max(p for tt, p in zip(t, pz) if tt < 3.3)
    end = pz[-1]
    assert top - z0 > 0.1  # followed the lift (0.2 m/s for 1.4 s, less what the person lags)
    assert top - end > 0.1  # and the lowering
    assert "faults: none" in rec.firmware_out
    assert any(s.float_active for _, s in rec.status)


def check_kill_firmware(rec: Record):
    assert rec.summary["firmware_rc"] == -9
    t = rec.column("t_s")
    v = [max(abs(r["vx_mps"]), abs(r["vy_mps"]), abs(r["length_rate_mps"])) for r in rec.truth]
    moving = [tt for tt, vv in zip(t, v) if vv > 0.05]
    assert moving, "the crane was not moving when the firmware was killed:\n" + rec.firmware_out[-1500:]
    # the drives' watchdogs (50 ms) then their quick stops bring every axis to rest
    assert max(v[-200:]) < 0.002
    assert rec.truth[-1]["drive_x"] != "operation_enabled"
    assert rec.truth[-1]["drive_y"] != "operation_enabled"


def check_silent(rec):
    # (a scheduling stall of the shared machine may time out the other sources a moment
    # before the angle sensor's own timeout: that stop is as good)
    _stopped_under_control(rec, "angle_sensor_timeout", first=("_timeout",))


def check_crc(rec):
    _stopped_under_control(rec, "e2e_errors")


def check_disagree(rec):
    # the Kalman innovation may see the Hall leave the encoder before the disagreement time
    _stopped_under_control(rec, "encoder_hall_disagreement", first=("implausible_physics",))


def check_slack(rec):
    # on the elastic rope the accelerometer, riding the rope, sees the cable unload a few
    # milliseconds before the tension has been below the slack threshold long enough
    _stopped_under_control(rec, "slack_cable", first=("implausible_physics",))


def check_reboot(rec: Record):
    """A drive that resets mid-run, over the bus: its fault and stop, then one fault reset
    configures it again (the service's background NMT master, SDO on the bus while the loop
    runs) and the crane moves on, the trolley's position carried over its counter's restart."""
    out = rec.firmware_out
    ev = rec.events()
    for said in ("drive Y booted (it reset)", "fault reset: drive Y configured again",
                 "drive Y (node 2): vendor 0x0043524E, product 0x00000402", "configured again, NMT start sent",
                 "drive Y operational again after its configuration: the fault reset applies"):
        assert said in out, out
    i = next(k for k, e in enumerate(ev) if "fault: drive_fault" in e)
    assert "-> CONTROLLED_STOP" in ev[i + 1] and any("CONTROLLED_STOP -> FAULT" in e for e in ev[i:]), out
    assert any(ln.split(" s: ", 1)[-1].startswith("reset: ") and "drive_fault" in ln for ln in out.splitlines()), out
    assert [e.split(": ", 2)[-1] for e in ev if "-> COOPERATION" in e] == ["mode: IDLE -> COOPERATION"] * 2, out
    assert "duration reached; faults: none" in out, out
    # the trolley moved after the recovery, and where the firmware thinks it is
    t, y = rec.column("script_t_s"), rec.column("y_m")
    moved = [yy for tt, yy in zip(t, y) if tt > 6.1]
    assert max(moved) - min(moved) > 0.03, (min(moved), max(moved))
    _commands_within_limits(rec)


def check_drive_faults(rec: Record):
    """A standard drive's own reports over the bus (scenario hil_drive_faults): the
    bridge's drive faults, its EMCY a drive fault and a stop; one fault reset (the control
    word's bit 7, held until the drive has left FAULT) and the crane moves again; then the
    winch drive's heartbeat lost, a drive fault and a stop to rest."""
    out = rec.firmware_out
    for said in ("drive X EMCY 0x1000 (Generic Error), error register 0x01 (generic)",
                 "fault reset: drive X told to reset its fault (control word bit 7)",
                 "drive X left its fault: the fault reset applies", "drive X EMCY error reset (its errors cleared)",
                 "drive Z: heartbeat lost"):
        assert said in out, out
    ev = rec.events()
    faults = [k for k, e in enumerate(ev) if "fault: drive_fault" in e]
    assert len(faults) == 2, out
    for i in faults:
        assert "-> CONTROLLED_STOP" in ev[i + 1] and "CONTROLLED_STOP -> FAULT" in ev[i + 2], out
    # (a stall of the shared machine may have timed out other sources meanwhile: reset too)
    assert any(ln.split(" s: ", 1)[-1].startswith("reset: ") and "drive_fault" in ln for ln in out.splitlines()), out
    assert [e.split(": ", 2)[-1] for e in ev if "-> COOPERATION" in e] == ["mode: IDLE -> COOPERATION"] * 2, out
    t, x = rec.column("script_t_s"), rec.column("x_m")
    moved = [xx for tt, xx in zip(t, x) if 5.0 < tt < 5.6]
    assert max(moved) - min(moved) > 0.02, (min(moved), max(moved))  # pushed again after the reset
    for axis in "XYZ":
        assert rec.commands[axis][-1][1].target_velocity_mps == 0.0
    assert abs(rec.truth[-1]["vx_mps"]) < 0.01 and abs(rec.truth[-1]["vy_mps"]) < 0.01


def _refused_at_start_up(folder: Path, said: str):
    """The firmware's start-up failed in one line (``said`` in it) and it never cycled."""
    out = (folder / "firmware.out").read_text()
    summary = json.loads((folder.parent / "summary.json").read_text())[folder.name]
    assert summary["firmware_rc"] == 3, out
    failed = [ln for ln in out.splitlines() if "drive start-up failed" in ln]
    assert len(failed) == 1 and said in failed[0], out
    assert "mode: STARTUP -> IDLE" not in out, out  # the loop never ran


STARTUP_REFUSED = {
    "wrong_drive": r"drive X (node 1): identity vendor 0x0043524E product 0x00000999, the EDS",
    "no_csv": "drive X (node 1): writing 0x6060:00 = 0x9: SDO abort 0x06090030: Value range of parameter exceeded",
}


def check_overload(rec: Record):
    """Overload inhibits lifting (SPEC 6): it latches, and the winch never lifts."""
    assert any("fault: overload" in e for e in rec.events())
    pz = rec.column("pz_m")
    assert max(pz) - pz[0] < 0.005  # the operator pulls up in float: nothing lifts
    assert all(c.target_velocity_mps >= 0.0 for _, c in rec.commands["Z"])
    assert rec.status[-1][1].lift_inhibited == 1


def check_kill_sim(rec: Record):
    assert rec.summary["sim_rc"] == -9
    assert rec.summary["firmware_rc"] == 0  # it kept running until told to stop
    assert max(rec.column("vx_mps")) > 0.05  # the crane was moving when the nodes died
    ev = rec.events()
    assert any("angle_sensor_timeout" in e for e in ev)
    # the simulator's record ends with it: what the firmware commanded after, from its signals
    tail = rec.signals[-50:]
    # it went on cycling well after the death (a second of its own periods: under
    # user-mode Linux on a loaded machine a period of the dead bus has cost 8 ms of wall)
    died = rec.truth[-1]["t_s"]
    assert rec.signals[-1]["t_s"] > died + 1.0, (died, rec.signals[-1]["t_s"])
    assert all(r[f"v_cmd_{a}_mps"] == 0.0 for r in tail for a in "xyz")


CHECKS = {name[6:]: fn for name, fn in globals().items() if name.startswith("check_")}


@pytest.mark.parametrize("case", REALTIME_CASES)
def test_realtime_over_udp_multicast(realtime_runs, case):
    if case in STARTUP_REFUSED:
        return _refused_at_start_up(realtime_runs / case, STARTUP_REFUSED[case])
    rec = Record(realtime_runs / case)
    CHECKS[case](rec)
    _commands_within_limits(rec)
    _no_motion_without_intent(rec)


@pytest.mark.parametrize("case", LOCKSTEP_CASES)
def test_lockstep_over_socketcan_in_uml(lockstep_runs, case):
    if case in STARTUP_REFUSED:
        return _refused_at_start_up(lockstep_runs / case, STARTUP_REFUSED[case])
    rec = Record(lockstep_runs / case)
    assert rec.summary["bus"] == "socketcan:vcan0" and rec.summary["clock"] == "lockstep"
    CHECKS[case](rec)
    _commands_within_limits(rec)
    _no_motion_without_intent(rec)
