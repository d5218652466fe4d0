"""The shared SPEC 14 checker catches what it is there to catch (break it on purpose)."""
import math
from types import SimpleNamespace

import pytest

from drivers.dbc import PERIOD_S
from drivers.frames import CW_ENABLE_OPERATION, CW_SHUTDOWN, DriveCommand, FirmwareMode
from firmware.config import Config
from hil_sim.invariants import InvariantChecker, intent_of_record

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


# -- intent (SPEC 14.1): the payload's truth, per axis (position, speed, operator force, cart speed)

def _payload_run(xs, vs, forces=None, carts=None, word=CW_ENABLE_OPERATION, mode=FirmwareMode.COOPERATION,
                 axis=0):
    """A run of ``len(xs)`` periods along one axis (the others still and untouched)."""
    c = InvariantChecker(CFG)
    forces = forces if forces is not None else [0.0] * len(xs)
    carts = carts if carts is not None else vs
    for k, (x, v, f, vc) in enumerate(zip(xs, vs, forces, carts)):
        row = [(0.0, 0.0, 0.0, 0.0)] * 3
        row[axis] = (x, v, f, vc)
        c.observe(k, _state(mode), _out(0.0, word=word), MID, tuple(row))
    return [w for _, w in c.violations if w.startswith("intent")]


def _profile(segments):
    """Positions and speeds of constant-speed segments [(seconds, m/s), ...] from 0."""
    xs, vs, x = [], [], 0.0
    for seconds, v in segments:
        for _ in range(round(seconds / PERIOD_S)):
            x += v * PERIOD_S
            xs.append(x)
            vs.append(v)
    return xs, vs


STILL = 1.0  # s at rest, past STILL_S


@pytest.mark.parametrize("back_mps,bad", [(-0.003, True), (-0.0008, False)])
def test_a_walk_back_after_the_let_go_is_caught(back_mps, bad):
    """Let go at 0.2 m/s, coasting on 0.1 m, then back 6 mm (2 s at 3 mm/s, below the still
    speed) or 1.6 mm: more than INTENT_M back from the furthest point is a violation."""
    xs, vs = _profile([(0.5, 0.2), (2.0, back_mps), (STILL, 0.0)])
    out = _payload_run(xs, vs)
    assert bool(out) == bad and all("walked back" in o and "X" in o for o in out), out


def test_a_creep_from_rest_is_caught_and_a_rest_is_not():
    xs, vs = _profile([(STILL, 0.0), (4.0, 0.002)])  # 8 mm at 2 mm/s, every period "still"
    out = _payload_run(xs, vs)
    assert len(out) == 1 and "moved +" in out[0]
    xs, vs = _profile([(STILL, 0.0), (4.0, 0.001)])  # 4 mm
    assert _payload_run(xs, vs) == []


def _swing_run(amplitude_m, cart_speed=0.0, seconds=12.0, length_m=2.8, decay_s=3.0, drift_mps=0.0):
    """A payload swinging about a cart (at rest, or carried at ``cart_speed`` that stops at
    0.5 s), its swing decaying over ``decay_s``, untouched; the cart drifting at ``drift_mps``."""
    c = InvariantChecker(CFG)
    w = math.sqrt(9.81 / length_m)
    cart, n = 1.0, round(seconds / PERIOD_S)
    for k in range(n):
        t = k * PERIOD_S
        vc = (cart_speed if t < 0.5 else 0.0) + drift_mps
        cart += vc * PERIOD_S
        a = amplitude_m * math.exp(-t / decay_s)
        x = cart + a * math.sin(w * t)
        v = vc + a * (w * math.cos(w * t) - math.sin(w * t) / decay_s)
        row = ((x, v, 0.0, vc), (1.0, 0.0, 0.0, 0.0), (-length_m, 0.0, 0.0, 0.0))
        c.observe(k, _state(), _out(0.0), MID, row, (cart, 1.0), length_m)
    return [w_ for _, w_ in c.violations if w_.startswith("intent")]


@pytest.mark.parametrize("amplitude_m", [0.003, 0.006, 0.02])
def test_a_swing_about_a_cart_at_rest_is_not_motion(amplitude_m):
    """Let go swinging about a cart at rest (the IDLE mode's, a wall's): the payload's
    turning points are below 5 mm/s for 0.5 s on a long cable (helper-28: a 3-6 mm swing was
    taken for two rests 5 mm apart); it is judged from where it settles under the cart."""
    assert _swing_run(amplitude_m) == []


def test_a_cart_drifting_under_its_settled_payload_is_caught():
    out = _swing_run(0.003, drift_mps=0.002)  # 2 mm/s for 12 s
    assert len(out) == 1 and "X untouched moved +" in out[0]


def test_a_swing_that_walks_the_payload_back_is_caught_when_carried_only():
    """Carried at 0.1 m/s, the cart stops under a swing it has left: the payload's furthest
    point is the swing's; it settles under the cart, back from it by about the amplitude."""
    assert _swing_run(0.01, cart_speed=0.1) != []
    assert _swing_run(0.01) == []


def test_a_touch_a_disabled_drive_or_an_autonomous_move_starts_the_judgement_again():
    xs, vs = _profile([(STILL, 0.0), (1.0, 0.01), (STILL, 0.0)])  # 10 mm between two rests
    assert _payload_run(xs, vs) != []
    n = round(STILL / PERIOD_S)
    pushed = [0.0] * n + [1.0] * (len(xs) - 2 * n) + [0.0] * n
    assert _payload_run(xs, vs, forces=pushed) == []
    assert _payload_run(xs, vs, word=CW_SHUTDOWN) == []
    assert _payload_run(xs, vs, mode=FirmwareMode.AUTONOMOUS) == []


def test_the_winch_is_judged_too():
    xs, vs = _profile([(STILL, 0.0), (2.0, 0.004)])  # the cable shortened 8 mm, untouched
    out = _payload_run(xs, vs, axis=2)
    assert len(out) == 1 and out[0].startswith("intent: Z")


def _record(xs, vs, drive="operation_enabled"):
    rows = []
    for k, (x, v) in enumerate(zip(xs, vs)):
        rows.append({"t_s": (k + 1) * PERIOD_S, "px_m": x, "x_m": x, "y_m": 1.0, "vpx_mps": v, "vx_mps": v, "py_m": 1.0,
                     "vpy_mps": 0.0,
                     "vy_mps": 0.0, "length_m": 1.2, "length_rate_mps": 0.0, "force_x_N": 0.0, "force_y_N": 0.0,
                     "force_z_N": 0.0, "drive_x": drive})
    return rows


def test_a_recorded_two_process_run_is_judged_as_a_lockstep_run():
    """The HIL runs' records (truth every period, the firmware's mode every 10 ms)."""
    xs, vs = _profile([(STILL, 0.0), (4.0, 0.002)])
    modes = [(k * 0.01, float(FirmwareMode.IDLE if k < 20 else FirmwareMode.COOPERATION)) for k in range(500)]
    found = intent_of_record(_record(xs, vs), modes)
    assert len(found) == 1 and "X untouched moved +" in found[0][1] and found[0][0] > STILL
    assert intent_of_record(_record(xs, vs, drive="switch_on_disabled"), modes) == []
    assert intent_of_record(_record(xs, vs), [(0.0, float(FirmwareMode.AUTONOMOUS))]) == []


def test_a_let_go_towards_a_wall_is_judged_inside_it():
    """Carried towards the +X wall and let go leaning 30 mm past it: the payload swings back
    under the cart held at the wall (helper-28: taken for a 92 mm walk-back); ending 11 mm
    short of the wall, the same return is a walk-back."""
    wall = CFG.geometry.workspace_x_m - CFG.limits.wall_margin_m
    for short, bad in ((0.0, False), (0.011, True)):
        xs, vs = _profile([(1.3, 0.1), (1.0, -(0.03 + short)), (STILL, 0.0)])
        xs = [wall - 0.1 + x for x in xs]  # 30 mm past the wall, back to 0 or 11 mm short of it
        assert abs(xs[-1] - (wall - short)) < 1e-6
        assert bool(_payload_run(xs, vs)) == bad


def test_a_light_touch_is_no_intent():
    """0.02 N resting on the payload does not switch the judgement off (helper-28: a walk-back
    of 65 mm passed under it); 1 N does."""
    xs, vs = _profile([(STILL, 0.0), (4.0, 0.002)])
    assert _payload_run(xs, vs, forces=[0.02] * len(xs)) != []
    assert _payload_run(xs, vs, forces=[1.0] * len(xs)) == []
