"""The shared SPEC 14 checker catches what it is there to catch (break it on purpose)."""
from types import SimpleNamespace

import pytest

from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION, CW_SHUTDOWN, DriveCommand, FirmwareMode
from firmware.config import Config
from hil_sim.invariants import InvariantChecker

CFG = Config()
A = CFG.limits.acceleration_max_mps2 * PERIOD_S
MID = (1.6, 1.0, 1.2)


def _state(mode=FirmwareMode.COOPERATION, homed=True):
    return SimpleNamespace(mode=mode, axes=[SimpleNamespace(homed=homed)] * 3)


def _out(x, y=0.0, z=0.0, word=CW_ENABLE_OPERATION):
    return SimpleNamespace(commands=[DriveCommand(int(word), v) for v in (x, y, z)])


def _run(seq, state=None, positions=MID):
    c = InvariantChecker(CFG)
    for k, out in enumerate(seq):
        c.observe(k, state or _state(), out, positions)
    return [v for _, v in c.violations]


def test_a_ramp_within_the_limits_is_clean():
    assert _run([_out(k * A) for k in range(100)]) == []


def test_a_step_beyond_the_acceleration_limit_is_caught():
    v = _run([_out(0.0), _out(0.0), _out(1.5 * A)])
    assert len(v) == 1 and v[0].startswith("accel: X")


def test_a_speed_beyond_the_limit_is_caught():
    v = _run([_out(CFG.limits.velocity_max_mps + 0.01)])
    assert any(x.startswith("speed: X") for x in v)


def test_a_disabled_drive_sent_a_speed_is_caught():
    assert any(x.startswith("disabled") for x in _run([_out(0.01, word=CW_SHUTDOWN)]))


def test_enabled_unhomed_is_caught():
    assert any(x.startswith("homing") for x in _run([_out(0.0)], state=_state(homed=False)))


@pytest.mark.parametrize("x,v,bad", [(3.3, 0.01, True), (3.3, -0.01, False), (0.0, -0.01, True), (1.0, 0.5, False)])
def test_further_out_at_a_wall_is_caught(x, v, bad):
    out = _run([_out(v)], positions=(x, 1.0, 1.2))
    assert any(o.startswith("wall: X") for o in out) == bad


def test_speeding_up_in_a_stop_is_caught():
    s = _state(FirmwareMode.CONTROLLED_STOP)
    assert any(x.startswith("stop") for x in _run([_out(0.5), _out(0.5 + A / 2)], state=s))
