"""The simulator as a process: command line, errors, and lockstep over a real bus."""
import csv
import json
import subprocess
import sys
from pathlib import Path

from conftest import must_run_on_ci

from drivers import netns


def _run(*args):
    return subprocess.run([sys.executable, "-m", "hil_sim", *args], capture_output=True, text=True,
                          timeout=60)


def test_help_names_the_options():
    out = _run("--help").stdout
    for opt in ("--scenario", "--interface", "--channel", "--clock", "--truth", "--frames"):
        assert opt in out


def test_bad_scenario_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[payload]\nmass_kg = -3\n[[faults]]\nkind = \"explode\"\n")
    proc = _run("--scenario", str(bad), "--interface", "virtual")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "payload.mass_kg = -3" in lines[0] and "faults[0].kind" in lines[0]
    assert "Traceback" not in proc.stderr


def test_unusable_bus_is_one_clear_line():
    proc = _run("--scenario", "push_release", "--interface", "udp_multicast")
    assert proc.returncode == 2 and "udp_multicast refused" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_shipped_scenarios_load():
    from hil_sim import scenario
    names = {p.stem for p in scenario.shipped()}
    assert {"push_release", "impulse", "float_lift", "demo", "sensor_dropout", "overload",
            "slack_cable"} <= names
    for p in scenario.shipped():
        assert scenario.load(p).run.duration_s > 0


def test_lockstep_process_over_udp_multicast(tmp_path):
    ok, why = netns.available()
    must_run_on_ci(ok, why)
    truth = tmp_path / "truth.csv"
    probe = Path(__file__).parent / "sim_process_probe.py"
    with netns.namespace("crane-sim") as ns:
        proc = subprocess.run(netns.exec_argv(ns, [sys.executable, str(probe), str(truth), "100"]),
                              capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[-1])
    full = [0x181, 0x182, 0x183, 0x190, 0x191, 0x192, 0x193]  # the drives' TPDO1, the sensors
    heartbeats = set()
    drive_heartbeats = {0x701: [], 0x702: [], 0x703: []}
    for k, (ids, due) in enumerate(zip(result["per_sync"], result["due"])):
        for hb in drive_heartbeats:
            if hb in ids:
                drive_heartbeats[hb].append(k)
        assert [i for i in ids if i not in drive_heartbeats] == due, (k, ids)
        assert set(full) <= set(ids) and (0x1A0 in ids) == (k % 25 == 0), (k, ids)
        heartbeats |= {i for i in ids if i >= 0x700}
    # in 100 SYNCs every node's heartbeat came (the others every 50 SYNCs); the drives' on
    # their producer time, 50 ms: every 25th SYNC from one producer time after power-on
    assert heartbeats == {0x701, 0x702, 0x703, 0x710, 0x711, 0x712, 0x713, 0x720}
    for hb, at in drive_heartbeats.items():
        assert len(at) == 4 and at[0] < 25 and all(b - a == 25 for a, b in zip(at, at[1:])), (hb, at)
    assert result["rc"] == 0 and "duration reached" in result["last"]
    rows = list(csv.DictReader(truth.open()))
    assert len(rows) == 100 and float(rows[-1]["t_s"]) == 0.2
    assert float(rows[-1]["tension_N"]) > 400  # the truth is in the file, not on the bus
