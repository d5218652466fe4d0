"""Bad input to every program is one line and exit status 2, never a traceback."""
import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import can
import pytest

from drivers.tracelog import TraceWriter

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "data" / "golden" / "hil_coop.log.gz"
HUGE = "9" * 400
#: a place even root cannot create a file in (sysfs), for "cannot write there"
READ_ONLY = Path("/sys/crane-test.csv")


def _run(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", *map(str, args)], capture_output=True, text=True, timeout=120,
                          cwd=cwd or ROOT, env=None if env is None else {**os.environ, **env})


def _run_many(*argvs):
    """Each argv as its own process, two at a time (each start-up costs a second or more)."""
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(lambda argv: _run(*argv), argvs))


def _refused(proc, says: str) -> None:
    """Exit status 2, one line on stderr that says what is wrong, no traceback."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-500:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert len(lines) == 1 and says in lines[0], proc.stderr[-2000:]


def _all_refused(cases) -> None:
    """cases: (argv, what the line must say)."""
    for (_, says), proc in zip(cases, _run_many(*(argv for argv, _ in cases))):
        _refused(proc, says)


@pytest.mark.parametrize("argv, says", [
    (["firmware", "--signals", "/nonexistent-dir/s.csv"], "no directory"),
    (["firmware", "--stats-json", "/nonexistent-dir/s.json"], "no directory"),
    (["firmware", "--duration", "nan"], "--duration"),
    (["firmware", "--duration", "-1"], "--duration"),
    (["firmware.replay", "offline", str(GOLDEN), "--tolerance", "nan"], "--tolerance"),
    (["firmware.replay", "offline", str(GOLDEN), "--tolerance", "-1"], "--tolerance"),
    (["firmware.replay", "offline", str(GOLDEN), "--signals", "/nonexistent-dir/s.csv"], "no directory"),
    (["firmware.replay", "play", str(GOLDEN), "--ids", "zz"], "--ids"),
    (["firmware.replay", "play", str(GOLDEN), "--speed", "0"], "--speed"),
    (["firmware.replay", "inspect", str(GOLDEN), "--bitrate", "0"], "--bitrate"),
    (["hil_sim", "--scenario", "demo", "--interface", "virtual", "--truth", "/nonexistent-dir/t.csv"],
     "no directory"),
    (["hil_sim.bench", "--scenario", "no-such-scenario"], "cannot read"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, says):
    """(each a case a user hit)"""
    _refused(_run(*argv), says)


@pytest.mark.parametrize("text, says", [
    (f"[horizontal]\nzeta = {HUGE}\n", "horizontal.zeta"),
    ("[angle_sensor]\nhall1_gain = 1.0\n[horizontal]\nzeta = 5.0\n", "renamed angle_sensor.x.hall_gain"),
    ("[angle_sensor]\nx = 3\n", "must be a table"),
    ("[angle_sensor.x]\nhall_gain = \"a\"\n", "angle_sensor.x.hall_gain"),
    ("[angle_sensor.z]\nhall_gain = 1.0\n", "angle_sensor.z: unknown key"),
    ("[cycle]\nrate_hz = 500.0\n", "[cycle]: no longer exists"),
    ("[blackbox]\nenabled = true\npath = \"/tmp/bb.txt\"\n", "blackbox.path"),
])
def test_bad_configuration_files_name_what_is_wrong(tmp_path, text, says):
    cfg = tmp_path / "site.toml"
    cfg.write_text(text)
    proc = _run("firmware", "--config", str(cfg))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert says in proc.stderr, proc.stderr
    if "renamed" in says:  # an old key does not hide the other problems
        assert "horizontal.zeta = 5.0" in proc.stderr


def test_output_paths_that_are_not_files_are_refused_before_the_loop_starts(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # nobody reads it: opening it would block the service for good
    for path in (fifo, tmp_path):
        proc = _run("firmware", "--interface", "virtual", "--duration", "1", "--signals", str(path))
        assert proc.returncode == 2 and "not a regular file" in proc.stderr, proc.stderr


#: the firmware alone on a virtual bus: no drives to bring up as NMT master
NO_DRIVES = "[drives]\nstartup = false\n"


def test_a_closed_stdout_does_not_lose_the_statistics(tmp_path):
    stats = tmp_path / "stats.json"
    cfg = tmp_path / "alone.toml"
    cfg.write_text(NO_DRIVES)
    proc = subprocess.run(f"{sys.executable} -m firmware --config {cfg} --interface virtual --duration 1 "
                          f"--stats-json {stats} | head -c 0", shell=True, capture_output=True, text=True,
                          timeout=60, cwd=ROOT)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert json.loads(stats.read_text())["cycles"] > 100


# -- 1. files that are not TOML text, for each program that reads TOML -----------------------

def _not_toml(tmp_path: Path) -> dict[str, Path]:
    files = {
        "binary": bytes(range(256)) * 4,
        "latin-1": '[run]\nname = "d\u00e9mo"\n'.encode("latin-1"),
        "utf-16": '[run]\nname = "demo"\n'.encode("utf-16"),
        "deep arrays": b"a=" + b"[" * 10000,
        "deep tables": b"a = " + b"{b = " * 2000 + b"1" + b"}" * 2000 + b"\n",
        "huge integer": b"[horizontal]\nzeta = " + b"9" * 5000 + b"\n",
    }
    paths = {}
    for kind, data in files.items():
        paths[kind] = tmp_path / f"{kind.replace(' ', '_')}.toml"
        paths[kind].write_bytes(data)
    paths["directory"] = tmp_path / "dir.toml"
    paths["directory"].mkdir()
    paths["fifo"] = tmp_path / "fifo.toml"
    os.mkfifo(paths["fifo"])  # nobody writes it: reading it would block for good
    return paths


WHY = {"binary": "not UTF-8", "latin-1": "not UTF-8", "utf-16": "UTF-16", "deep arrays": "nested too deeply",
       "deep tables": "nested too deeply", "huge integer": "not valid TOML", "directory": "not a regular file",
       "fifo": "not a regular file"}


def test_1_toml_that_is_not_text_or_too_deep_is_one_line_for_every_program(tmp_path):
    paths = _not_toml(tmp_path)
    cases = [(["firmware", "--config", path, "--interface", "virtual", "--duration", "1"], WHY[kind])
             for kind, path in paths.items()]
    cases += [(["hil_sim", "--scenario", paths[kind], "--interface", "virtual"], WHY[kind])
              for kind in ("latin-1", "utf-16", "deep tables", "fifo")]
    cases += [(["firmware.replay", "offline", GOLDEN, "--config", paths[kind]], WHY[kind])
              for kind in ("binary", "deep arrays", "directory")]
    _all_refused(cases)


# -- 2. interfaces the product does not run on ----------------------------------------------

def test_2_an_unsupported_interface_is_refused_by_every_program(tmp_path):
    cfg = tmp_path / "slcan.toml"
    cfg.write_text('[bus]\ninterface = "slcan"\nchannel = "/dev/ttyACM0"\n')
    _all_refused([
        (["firmware", "--interface", "socketcand", "--duration", "1"], "--interface"),
        (["hil_sim", "--scenario", "demo", "--interface", "socketcand"], "--interface"),
        (["firmware.replay", "play", GOLDEN, "--interface", "socketcand"], "--interface"),
        (["firmware", "--config", cfg, "--duration", "1"], "bus.interface = 'slcan'"),
    ])


# -- 3. durations --------------------------------------------------------------------------

def test_3_a_duration_must_be_finite_and_above_0(tmp_path):
    cases = [(["firmware", "--interface", "virtual", "--duration", d], "--duration") for d in ("nan", "inf", "-1", "0")]
    cases += [(["hil_sim", "--scenario", "demo", "--interface", "virtual", "--duration", d], "--duration")
              for d in ("nan", "inf", "-1", "0")]
    cases += [(["hil_sim", "--scenario", "demo", "--interface", "virtual", "--idle-timeout", "nan"], "--idle-timeout"),
              (["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--gap", "nan"], "--gap"),
              (["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--skip", "-inf"], "--skip")]
    _all_refused(cases)


# -- 4. output files that cannot be written ----------------------------------------------------

def test_4_unwritable_output_paths_are_refused_before_starting(tmp_path):
    _all_refused([
        (["firmware", "--interface", "virtual", "--duration", "1", "--signals", tmp_path], "not a regular file"),
        (["firmware", "--interface", "virtual", "--duration", "1", "--stats-json", tmp_path / "no" / "s.json"],
         "no directory"),
        (["firmware", "--interface", "virtual", "--duration", "1", "--stats-json", READ_ONLY], "cannot write there"),
        (["firmware", "--interface", "virtual", "--duration", "1", "--signals", READ_ONLY], "cannot write there"),
        (["hil_sim", "--scenario", "demo", "--interface", "virtual", "--truth", READ_ONLY], "cannot write there"),
        (["firmware.replay", "offline", GOLDEN, "--json", READ_ONLY], "cannot write there"),
    ])
    assert not READ_ONLY.exists()


# -- 5, 6, 10. the replay tool's numbers and identifiers -----------------------------------------

def test_5_play_speed_must_be_finite_and_above_0():
    _all_refused([(["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--speed", v], "--speed")
                  for v in ("0", "-1", "nan", "inf")])


def test_6_play_identifiers_must_be_hex():
    _all_refused([(["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--ids", v], "--ids")
                  for v in ("zz", "180,zz", "-1", "20000000")]
                 + [(["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--exclude-ids", "0x"],
                     "--exclude-ids")])


def test_10_tolerance_must_be_finite_and_not_negative():
    _all_refused([(["firmware.replay", "offline", GOLDEN, "--tolerance", v], "--tolerance")
                  for v in ("nan", "inf", "-1e-4")])


# -- 7. trace suffixes python-can cannot write ---------------------------------------------------

def test_7_an_output_trace_must_have_a_suffix_python_can_writes(tmp_path):
    _all_refused([
        (["firmware.replay", "offline", GOLDEN, "--out-trace", tmp_path / "commands.txt"], "suffix"),
        (["firmware.replay", "offline", GOLDEN, "--out-trace", tmp_path / "commands.blf.gz"], "suffix"),
        (["firmware.replay", "offline", GOLDEN, "--out-trace", tmp_path / "commands.mf4"], "suffix"),
        (["hil_sim", "--scenario", "demo", "--interface", "virtual", "--frames", tmp_path / "frames"], "suffix"),
    ])
    assert not list(tmp_path.iterdir())


# -- 8. a corrupt meta file beside a black-box trace -----------------------------------------

def test_8_a_corrupt_meta_beside_the_trace_is_refused(tmp_path):
    metas = {"not json": "{config: 1", "not an object": "[1, 2]",
             "config not an object": '{"config": 3}',
             "fingerprint not a string": '{"config": {"horizontal": {}}, "config_fingerprint": 5}',
             "utf-16": '{"config": {}}'.encode("utf-16")}
    cases = []
    for k, text in enumerate(metas.values()):
        trace = tmp_path / f"rec{k}.log.gz"
        shutil.copy(GOLDEN, trace)
        meta = tmp_path / f"rec{k}.meta.json"
        meta.write_bytes(text if isinstance(text, bytes) else text.encode())
        cases.append((["firmware.replay", "offline", trace], f"{meta}: not a black-box meta file"))
    _all_refused(cases)


# -- 9. a black box that cannot record -----------------------------------------------------------

def test_9_a_black_box_path_that_is_a_directory_or_of_no_format_stops_the_start(tmp_path):
    (tmp_path / "dir.log").mkdir()
    os.mkfifo(tmp_path / "fifo.log")
    cases = []
    for name, says in (("dir.log", "not a regular file"), ("fifo.log", "not a regular file"),
                       ("bb.mf4", "its suffix picks the format"), ("bb.log.gz", "its suffix picks the format")):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(f'[blackbox]\nenabled = true\npath = "{tmp_path / name}"\n')
        cases.append((["firmware", "--config", cfg, "--interface", "virtual", "--duration", "1"],
                      f"blackbox.path = {str(tmp_path / name)!r}: {says}"))
    cfg = tmp_path / "ro.toml"
    cfg.write_text(f'[blackbox]\nenabled = true\npath = "{READ_ONLY.parent / "bb" / "bb.log"}"\n')
    cases.append((["firmware", "--config", cfg, "--interface", "virtual", "--duration", "1"], "cannot record there"))
    _all_refused(cases)


# -- 11. the bus load of short traces -----------------------------------------------------------

def test_11_inspect_gives_no_absurd_bus_load_for_a_short_trace(tmp_path):
    two = tmp_path / "two.log"
    with TraceWriter(two) as w:  # two frames 0.1 ms apart: once 13,500,000 %
        w.write(can.Message(timestamp=1.0, arbitration_id=0x80, data=bytes([1]), is_extended_id=False))
        w.write(can.Message(timestamp=1.0001, arbitration_id=0x192, data=bytes(4), is_extended_id=False))
    same = tmp_path / "same.log"
    with TraceWriter(same) as w:  # timestamps that are no live recording's: 3000 frames in 3 ms
        for k in range(3000):
            w.write(can.Message(timestamp=1.0 + k * 1e-6, arbitration_id=0x80, data=bytes([1]), is_extended_id=False))
    short, dense = _run_many(["firmware.replay", "inspect", two], ["firmware.replay", "inspect", same])
    for proc in (short, dense):
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
        load = next(line for line in proc.stdout.splitlines() if line.startswith("bus load:"))
        assert "n/a" in load and not re.search(r"\d+(\.\d+)? %", load), load
    assert "shorter than one SYNC period" in short.stdout


# -- 12. the simulator's sensors at their rails ------------------------------------------------

def test_12_the_simulator_saturates_every_signal_at_its_dbc_range_instead_of_crashing():
    """A cable longer than the Hall's 4.095 m, a push that swings it past the Hall's 0.8 rad
    and a load cell drifting past its range: every node still answers, at its rail."""
    from drivers.codec import Codec
    from hil_sim import scenario
    from hil_sim.sim import Simulator

    codec = Codec()
    sc = scenario.from_dict({
        "payload": {"mass_kg": 5.0, "cable_length_m": 4.5},
        "gantry": {"hold_carts": True},
        "operator": [{"kind": "impulse", "start_s": 0.1, "duration_s": 0.3, "force_x_N": 200.0}],
        "faults": [{"kind": "drift", "source": "LOAD_CELL", "start_s": 0.0, "drift_per_s": 1000.0}]})
    sim = Simulator(sc, codec)
    hall = codec.specs["CABLE_ANGLE"].message.get_signal_by_name("theta1_hall_rad")
    seen: dict[str, float] = {}
    swing = 0.0
    for _ in range(1000):
        for msg in sim.period():  # an EncodeError here was the crash
            spec = codec.by_id[msg.arbitration_id]
            frame, _ = codec.decode(spec, msg.data)  # and every frame passes the firmware's range check
            if spec.name == "CABLE_ANGLE":
                seen["hall"] = max(seen.get("hall", 0.0), frame.theta1_hall_rad)
            elif spec.name == "WINCH_SENSOR":
                seen["length"] = frame.cable_hall_m
            elif spec.name == "LOAD_CELL":
                seen["tension"] = frame.tension_N
        swing = max(swing, sim.plant.angles()[0])
    assert swing > 1.0  # the cable swung well past what the Hall can read
    assert seen["hall"] == pytest.approx(hall.maximum, abs=1e-9)
    assert seen["length"] == pytest.approx(4.095)
    assert seen["tension"] == pytest.approx(980.0, abs=0.03)


# -- 13. bit rates -------------------------------------------------------------------------

def test_13_a_bitrate_must_be_a_can_bit_rate():
    _all_refused([
        (["firmware", "--interface", "virtual", "--duration", "1", "--bitrate", "0"], "--bitrate"),
        (["hil_sim", "--scenario", "demo", "--interface", "virtual", "--bitrate", "-500000"], "--bitrate"),
        (["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--bitrate", "1000000000000"], "--bitrate"),
        (["firmware.replay", "inspect", GOLDEN, "--bitrate", "0.5"], "--bitrate"),
        (["drivers.busload", "--bitrate", "0"], "--bitrate"),
    ])


# -- 14. under systemd: the watchdog, and the journal gets every event --------------------------

def test_14_a_keep_alive_slower_than_half_the_units_watchdog_is_refused(tmp_path):
    cfg = tmp_path / "slow.toml"
    cfg.write_text("[service]\nwatchdog_interval_s = 1.5\n" + NO_DRIVES)
    argv = ["firmware", "--config", cfg, "--interface", "virtual", "--duration", "1"]
    _refused(_run(*argv, env={"WATCHDOG_USEC": "2000000"}), "service.watchdog_interval_s = 1.5")
    assert _run(*argv, env={"WATCHDOG_USEC": "4000000"}).returncode == 0  # WatchdogSec=4 leaves it room


def test_14_quiet_hides_only_the_periodic_statistics_never_the_events(tmp_path):
    cfg = tmp_path / "stats.toml"
    cfg.write_text("[service]\nstats_interval_s = 0.5\n" + NO_DRIVES)
    argv = ["firmware", "--config", cfg, "--interface", "virtual", "--lockstep", "--duration", "3"]
    loud, quiet = _run_many(argv, [*argv, "--quiet"])
    for proc in (loud, quiet):
        assert proc.returncode == 0, proc.stderr
        # no node answers: after the start-up grace the sources time out, a fault and a mode change
        assert "fault: angle_sensor_timeout" in proc.stdout and "mode: STARTUP -> FAULT" in proc.stdout
    stats = lambda proc: sum(line.startswith("crane-firmware: cycles") for line in proc.stdout.splitlines())
    assert stats(loud) >= 5 and stats(quiet) == 1  # (the last one at exit)


# -- other bad input found going through the programs -----------------------------------------

def test_other_bad_input_found_by_hand(tmp_path):
    os.mkfifo(tmp_path / "fifo.log")
    nan_time = tmp_path / "nan.csv"
    nan_time.write_text("timestamp,arbitration_id,extended,remote,error,dlc,data\nnan,0x080,0,0,0,1,AQ==\n")
    (tmp_path / "not.dbc").write_text("this is not a DBC\n")
    _all_refused([
        (["firmware.replay", "inspect", tmp_path / "fifo.log"], "not a regular file"),  # blocked for good
        (["firmware.replay", "inspect", nan_time], "has no time"),  # a traceback in the bus load
        (["firmware.replay", "play", nan_time, "--interface", "virtual"], "has no time"),  # sleep(nan)
        (["firmware", "--config", "/dev/zero"], "not a regular file"),  # read for ever
        (["hil_sim", "--scenario", "demo", "--interface", "virtual", "--realtime-priority", "200"],
         "--realtime-priority"),
        (["firmware.replay", "play", GOLDEN, "--interface", "virtual", "--loop", "0"], "--loop"),
        (["drivers.busload", "--dbc", tmp_path / "not.dbc"], "not this product's DBC"),
        (["hil_sim.bench", "--out", GOLDEN], "not a directory"),
    ])
