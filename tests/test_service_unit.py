"""The systemd unit: accepted by systemd-analyze verify, exposure at most 2.0, and its
timeouts no shorter than what the configuration allows."""
import dataclasses
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from firmware import config as cfgmod

UNIT = Path(__file__).resolve().parent.parent / "firmware" / "deploy" / "crane-firmware@.service"
needs_systemd = pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")


def _instance_with_real_binary(tmp_path, channel="can1"):
    """The template as installed, its ExecStart pointing at this venv's crane-firmware,
    and the path of one instance of it (systemd finds the template beside it)."""
    binary = Path(sys.executable).parent / "crane-firmware"
    text = UNIT.read_text().replace("/opt/crane-assist/.venv/bin/crane-firmware", str(binary))
    (tmp_path / UNIT.name).write_text(text)
    return tmp_path / f"crane-firmware@{channel}.service"


def _setting(name: str) -> str:
    values = re.findall(rf"^{name}=(.*)$", UNIT.read_text(), re.MULTILINE)
    assert len(values) == 1, (name, values)
    return values[0].strip()


def _seconds(value: str) -> float:
    assert re.fullmatch(r"\d+(\.\d+)?s?", value), f"write it in plain seconds: {value}"
    return float(value.rstrip("s"))


@needs_systemd
def test_security_exposure_at_most_2(tmp_path):
    out = subprocess.run(["systemd-analyze", "security", "--offline=true", str(_instance_with_real_binary(tmp_path))],
                         capture_output=True, text=True).stdout
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", out)
    assert m, out[-500:]
    assert float(m.group(1)) <= 2.0


@needs_systemd
def test_verify_accepts_an_instance(tmp_path):
    proc = subprocess.run(["systemd-analyze", "verify", str(_instance_with_real_binary(tmp_path))],
                          capture_output=True, text=True)
    complaints = [line for line in (proc.stdout + proc.stderr).splitlines() if "crane-firmware" in line]
    assert proc.returncode == 0 and not complaints, proc.stdout + proc.stderr


def test_unit_asks_for_what_the_loop_does():
    text = UNIT.read_text()
    for line in ("Type=notify", "WatchdogSec=", "KillSignal=SIGTERM", "Restart=on-failure",
                 "LimitRTPRIO=", "AF_CAN"):
        assert line in text


def test_the_instance_is_the_channel_it_binds_to_and_runs_on():
    """Whatever the configured channel: crane-firmware@can1 binds to can1 and runs on it."""
    assert _setting("BindsTo") == "sys-subsystem-net-devices-%i.device"
    assert "sys-subsystem-net-devices-%i.device" in _setting("After").split()
    assert "--channel %i" in _setting("ExecStart")
    assert "can0" not in "".join(line for line in UNIT.read_text().splitlines() if not line.startswith("#"))


def test_the_journal_gets_the_events_and_bad_input_is_not_restarted():
    assert "--quiet" not in _setting("ExecStart")  # (it hides only the periodic statistics now, all the same)
    assert _setting("RestartPreventExitStatus") == "2"  # bad configuration: no restart loop


def _field(cls, name):
    return next(f for f in dataclasses.fields(cls) if f.name == name)


def test_the_stop_timeout_covers_the_longest_controlled_stop_the_configuration_allows():
    # the loop gives a controlled stop stop_timeout_s and half a second more, then exits
    longest_stop_s = _field(cfgmod.SafetyConfig, "stop_timeout_s").metadata["hi"] + 0.5
    margin_s = 10.0  # the last status frame, the outboxes' flush, the interpreter's exit
    assert _seconds(_setting("TimeoutStopSec")) >= longest_stop_s + margin_s


def test_the_watchdog_leaves_the_default_keep_alive_room():
    """A larger [service] watchdog_interval_s than half of WatchdogSec is refused at start
    (tests/test_cli_bad_input.py); the shipped configuration must fit the shipped unit."""
    assert cfgmod.load().service.watchdog_interval_s <= _seconds(_setting("WatchdogSec")) / 2
