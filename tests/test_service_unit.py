"""The systemd unit: accepted by systemd-analyze verify, exposure at most 2.0."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parent.parent / "firmware" / "deploy" / "crane-firmware.service"
pytestmark = pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")


def _unit_with_real_binary(tmp_path):
    """The unit as installed, its ExecStart pointing at this venv's crane-firmware."""
    binary = Path(sys.executable).parent / "crane-firmware"
    text = UNIT.read_text().replace("/opt/crane-assist/.venv/bin/crane-firmware", str(binary))
    path = tmp_path / "crane-firmware.service"
    path.write_text(text)
    return path


def test_security_exposure_at_most_2(tmp_path):
    out = subprocess.run(["systemd-analyze", "security", "--offline=true", str(_unit_with_real_binary(tmp_path))],
                         capture_output=True, text=True).stdout
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", out)
    assert m, out[-500:]
    assert float(m.group(1)) <= 2.0


def test_verify_accepts_it(tmp_path):
    proc = subprocess.run(["systemd-analyze", "verify", str(_unit_with_real_binary(tmp_path))],
                          capture_output=True, text=True)
    complaints = [line for line in (proc.stdout + proc.stderr).splitlines() if "crane-firmware" in line]
    assert proc.returncode == 0 and not complaints, proc.stdout + proc.stderr


def test_unit_asks_for_what_the_loop_does():
    text = UNIT.read_text()
    for line in ("Type=notify", "WatchdogSec=", "KillSignal=SIGTERM", "Restart=on-failure",
                 "LimitRTPRIO=", "AF_CAN"):
        assert line in text
