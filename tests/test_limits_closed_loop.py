"""Every limit saturated in closed loop (issue 17), where test_supervision does not
already: a long push at the speed limit along X and Y (the command reaches the limit,
never passes it, and gets there at the acceleration limit, never faster), and a stop
(dead-man released) at speed near the walls test_supervision leaves out (-X, +Y, -Y;
it has +X). test_supervision has the long push into each of the four walls and float
at both ends of its range; test_limits has the limits' arithmetic.

Lockstep, seeded; limits from the configuration. The shared checker (conftest) holds
on every run too; these assert the thresholds themselves, from both sides.
"""
from __future__ import annotations

import numpy as np
import pytest

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode
from firmware.config import Config
from firmware.safety import STOPPING, Fault
from hil_sim.experiments.cases import COOPERATION_AT_S, person
from hil_sim.experiments.common import config, scenario
from hil_sim.lockstep import Lockstep

CFG = Config()
LIM, GEO = CFG.limits, CFG.geometry
#: the commands on the wire are rounded to 0.1 mm/s
WIRE = 1.5e-4


def _walls(i: int) -> tuple[float, float]:
    workspace = (GEO.workspace_x_m, GEO.workspace_y_m)[i]
    return LIM.wall_margin_m, workspace - LIM.wall_margin_m


def _coop(seconds, operator, gantry, events=(), seed=3):
    scn = scenario("limits", 1.25, seconds, seed, gantry=gantry,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"}, *events],
                   operator=operator)
    ls = Lockstep(scn, config())
    return ls, ls.run(seconds)


@pytest.mark.parametrize("axis,direction", [("x", 1), ("y", -1)])
def test_a_long_push_runs_at_the_speed_limit_and_gets_there_at_the_acceleration_limit(axis, direction):
    """He wants 1.5 times the speed limit and pushes with up to 150 N from near one wall
    towards the other: the command reaches limits.velocity_max_mps and holds it
    (within 1 mm/s) for at least half a second, never beyond it; it changes by at most
    limits.acceleration_max_mps2 per period and does so at that limit on the way up
    (the admittance asks for more: 150 N on 45 kg); then the wall curve brakes it
    and the cart ends inside the far wall. Checked against a speed limit 5 % high
    and 5 % low and an acceleration limit 20 % high in control/limits.py."""
    i = "xy".index(axis)
    lo, hi = _walls(i)
    start = lo + 0.25 if direction > 0 else hi - 0.25
    gantry = {"x_m": 1.65, "y_m": 1.075} | {f"{axis}_m": start}
    v_max, a_max = LIM.velocity_max_mps, LIM.acceleration_max_mps2
    ls, rec = _coop(5.5, [person(axis, 1.5 * v_max * direction, 1.2, 10.0, max_force_N=150.0)], gantry)
    cmd = np.array([c[i] for c in rec.commands]) * direction
    # (no reversal: at most a few mm/s back, the sway damping at the far wall)
    assert cmd.max() <= v_max + WIRE and cmd.min() >= -0.01, (cmd.max(), cmd.min())
    at_limit = np.count_nonzero(cmd > v_max - 1e-3) * PERIOD_S
    assert at_limit >= 0.5, at_limit
    dv = np.diff(cmd) / PERIOD_S
    assert np.abs(dv).max() <= a_max + WIRE / PERIOD_S, np.abs(dv).max()
    rising = dv[: int(np.argmax(cmd > v_max - 1e-3))]
    assert np.count_nonzero(rising > a_max - 0.05) >= 5, rising.max()  # saturated, not merely below
    pos = np.array([r[f"{axis}_m"] for r in rec.truth])
    assert lo - 1e-3 <= pos.min() and pos.max() <= hi + 1e-3
    far = hi if direction > 0 else lo
    assert abs(pos[-1] - far) < 0.05, pos[-1]
    # (150 N held against the wall swings the load: an overload, which only inhibits lifting)
    assert not ls.state.faults & STOPPING, ls.state.faults


@pytest.mark.parametrize("release_s", [2.8, 3.2])
@pytest.mark.parametrize("axis,direction", [("x", -1), ("y", 1), ("y", -1)])
def test_a_stop_at_speed_near_each_other_wall_ends_before_it(axis, direction, release_s):
    """test_supervision's stop near the +X wall, towards the other three: 0.9 m/s from
    1.6 m off the wall, the dead-man released at full speed 0.6 m before the wall
    (2.8 s) or while the wall curve brakes it, 0.25 m before (3.2 s). The cart was
    moving (at least 0.3 m/s when released), comes to rest inside the wall (never
    beyond wall_margin_m from the workspace's end), and is IDLE without a wall breach.
    Checked against a stop that ignores the wall curve, on a curve at the acceleration
    limit: the 3.2 s cases end 4-5 mm from the workspace's end."""
    i = "xy".index(axis)
    lo, hi = _walls(i)
    start = hi - 1.6 if direction > 0 else lo + 1.6
    gantry = {"x_m": 1.65, "y_m": 1.075} | {f"{axis}_m": start}
    ls, rec = _coop(release_s + 2.5, [person(axis, 0.9 * direction, 1.2, 20.0, max_force_N=150.0)], gantry,
                    events=[{"at_s": release_s, "deadman": "off"}])
    t = np.array([r["t_s"] for r in rec.truth])
    pos = np.array([r[f"{axis}_m"] for r in rec.truth])
    vel = np.array([r[f"v{axis}_mps"] for r in rec.truth])
    assert abs(vel[np.searchsorted(t, release_s)]) > 0.3, vel[np.searchsorted(t, release_s)]
    assert lo - 1e-3 <= pos.min() and pos.max() <= hi + 1e-3, (pos.min(), pos.max())
    assert abs(vel[-1]) < 0.01
    assert not ls.state.faults & Fault.WALL_BREACH
    assert ls.state.mode == FirmwareMode.IDLE
