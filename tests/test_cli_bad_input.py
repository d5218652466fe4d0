"""Bad input to every program is one line and exit status 2, never a traceback."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "data" / "golden" / "hil_coop.log.gz"
HUGE = "9" * 400


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd or ROOT)


@pytest.mark.parametrize("argv, says", [
    (["firmware", "--signals", "/nonexistent-dir/s.csv"], "no directory"),
    (["firmware", "--stats-json", "/nonexistent-dir/s.json"], "no directory"),
    (["firmware", "--duration", "nan"], "--duration"),
    (["firmware", "--duration", "-1"], "--duration"),
    (["firmware.replay", "offline", str(GOLDEN), "--tolerance", "nan"], "--tolerance"),
    (["firmware.replay", "offline", str(GOLDEN), "--tolerance", "-1"], "--tolerance"),
    (["firmware.replay", "offline", str(GOLDEN), "--signals", "/nonexistent-dir/s.csv"], "No such file"),
    (["firmware.replay", "play", str(GOLDEN), "--ids", "zz"], "--ids"),
    (["firmware.replay", "play", str(GOLDEN), "--speed", "0"], "--speed"),
    (["firmware.replay", "inspect", str(GOLDEN), "--bitrate", "0"], "--bitrate"),
    (["hil_sim", "--scenario", "demo", "--interface", "virtual", "--truth", "/nonexistent-dir/t.csv"],
     "cannot write"),
    (["hil_sim.bench", "--scenario", "no-such-scenario"], "cannot read"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, says):
    """(each a case a user hit)"""
    proc = _run(*argv)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and says in proc.stderr
    assert len(proc.stderr.strip().splitlines()) <= 6  # argparse's usage and one line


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


def test_a_closed_stdout_does_not_lose_the_statistics(tmp_path):
    stats = tmp_path / "stats.json"
    proc = subprocess.run(f"{sys.executable} -m firmware --interface virtual --duration 1 --stats-json {stats} "
                          "| head -c 0", shell=True, capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert json.loads(stats.read_text())["cycles"] > 100
