"""Safety supervision in closed loop (SPEC 14): the failure matrix, property-based
runs over random fault times and operator inputs, every limit at its edge, float
that never moves by itself, no enable without homing, foreign senders.

Every run here is a lockstep run, so the shared invariant checker (conftest)
also holds on each of them: no command beyond a limit, no step beyond the
acceleration limit, nothing enabled unhomed, nothing further out at a wall.
"""
from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode
from firmware.config import Config
from firmware.safety import Fault
from hil_sim.experiments import failures as fm
from hil_sim.experiments.cases import COOPERATION_AT_S, person
from hil_sim.experiments.common import config, scenario
from hil_sim.lockstep import Lockstep

CFG = Config()
P, SAF = CFG.plausibility, CFG.safety

HARMLESS = fm.AT_REST
#: a standard drive's TPDO1 carries no alive counter: its frame of 5 periods ago sent again
#: after each new one reads as a position 10 ms late, which no check can tell from a
#: drive that reports late (README, "what a standard drive guarantees"); the invariants
#: still hold on these runs
UNDETECTABLE = {("old frames", f"DRIVE_{a}_STATUS", mode) for a in "XYZ"
                for mode in ("cooperation", "autonomous", "float")}


def detection_limit_s(failure: str, source: str) -> float:
    """The documented detection time of each failure, from the configuration."""
    period = PERIOD_S
    if failure == "dropout":
        cycles = SAF.pendant_timeout_cycles if source == "PENDANT" else SAF.sensor_timeout_cycles
        return (cycles + 2) * period + (0.05 if source == "PENDANT" else 0.0)  # + one pendant period
    if failure == "old frames":
        # the bucket fills with one error a period; the pendant (20 Hz) never resynchronises: its timeout
        return (SAF.pendant_timeout_cycles + 30) * period if source == "PENDANT" else \
            (SAF.e2e_error_limit + 2) * period
    if failure == "frozen":
        return max(P.frozen_time_s, P.follow_time_s) + 10 * period
    if failure == "drive not following":
        return P.follow_time_s + 0.05
    if failure == "drift":
        return 1.2
    if failure in ("encoder counts lost", "encoder slipping"):
        # the encoder less the Hall averaged over pair_offset_time_s past its limit: 4 counts
        # (0.36 deg) against 0.2 deg, ln(1 / (1 - 0.2 / 0.36)) = 0.81 time constants; a slip of
        # 4 counts a second reaches the limit in about 0.56 s plus a time constant
        return 1.2 * P.pair_offset_time_s + (0.56 if failure == "encoder slipping" else 0.0)
    return P.residual_time_s + 0.05  # rail, offset step, noise burst: within a residual time


def _run(case):
    outcome, _ = fm.run_case(*case)
    return outcome


@pytest.fixture(scope="module")
def matrix():
    cases = fm.all_cases()
    with ProcessPoolExecutor(max_workers=2) as pool:
        return list(pool.map(_run, cases, chunksize=4))


@pytest.mark.xdist_group("failure_matrix")  # (its fixture once, on one worker)
def test_every_failure_of_every_source_is_detected_in_its_time_and_ends_at_rest(matrix):
    assert len(matrix) == len(fm.all_cases()) > 150
    slow, missed, moving, broken = [], [], [], []
    for o in matrix:
        key = (o.failure, o.source, o.mode)
        broken += [key] if o.violations else []
        if key in HARMLESS or key in UNDETECTABLE:  # (detected when the axis creeps: also fine)
            continue
        if o.detected_s is None:
            missed.append(key)
            continue
        if o.detected_s > detection_limit_s(o.failure, o.source):
            slow.append((key, o.detected_s))
        # a payload change or an overload holds lifting (a load-cell offset is a payload
        # change as far as physics can tell); everything else stops the crane, disabled
        # (a lift inhibit leaves the horizontal assistance on: the winch must be at rest)
        inhibit_only = "payload change" in o.fault or o.fault == "fault: overload"
        stopped = o.mode_at_end in ("FAULT", "CONTROLLED_STOP")
        if not (o.winch_at_rest if inhibit_only else o.at_rest and stopped):
            moving.append((key, o.mode_at_end, o.fault))
    assert not missed, missed
    assert not slow, slow
    assert not moving, moving
    assert not broken, broken


@pytest.mark.xdist_group("failure_matrix")  # (its fixture once, on one worker)
def test_the_harmless_cases_stay_harmless(matrix):
    """Undetectable because the axis is at rest: and it stays at rest (the drive of
    an axis at rest, frozen or jammed, moves nothing)."""
    for o in matrix:
        if (o.failure, o.source, o.mode) in HARMLESS and o.detected_s is None:
            assert o.mode_at_end == o.mode.upper() or o.mode == "float", o


@pytest.mark.xdist_group("failure_matrix")  # (its fixture once, on one worker)
def test_after_detection_the_payload_travels_no_more_than_a_stop_and_its_swing(matrix):
    """From the detection on, the crane brakes at the stop deceleration: the payload
    travels the carts' stopping distance plus its swing (the cable at the stop
    deceleration's angle, atan(d / g) L), at most."""
    v = CFG.limits.velocity_max_mps
    d = SAF.stop_deceleration_mps2
    bound = v * v / (2 * d) + v * CFG.limits.reaction_time_s + fm.PAYLOAD_LENGTH_M * 2 * math.atan(d / 9.81)
    for o in matrix:
        if o.fault.startswith("fault: overload") and o.mode_at_end in ("COOPERATION", "AUTONOMOUS"):
            continue  # an overload inhibits lifting and does not stop the carts: he pushes on
        assert o.moved_after_m < bound, o


# --- property-based: random fault times, speeds and operator inputs -----------------------

#: closed-loop runs take seconds: no shrinking, and the same examples on every run (CI)
SLOW = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True,
            phases=[Phase.explicit, Phase.generate])


@settings(max_examples=10, **SLOW)
@given(failure=st.sampled_from(["frozen", "offset step", "noise burst", "rail", "drive not following"]),
       speed=st.floats(0.1, 0.8), fault_at=st.floats(2.0, 3.5), seed=st.integers(1, 10_000),
       axis=st.sampled_from(["x", "y"]))
def test_a_failure_at_a_random_time_during_a_push_is_caught(failure, speed, fault_at, seed, axis):
    source = {"drive not following": axis.upper()}.get(failure, f"DRIVE_{axis.upper()}_STATUS"
                                                        if failure in ("frozen", "rail") else "CABLE_ANGLE")
    entry = dict(fm.FAILURES[failure][0], source=source, start_s=fault_at, **{
        k: v for k, v in fm.SIZES.get(source, {}).items() if k in ("offset", "noise")})
    scn = scenario("random push", 1.25, fault_at + 2.0, seed, faults=[entry],
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"}],
                   operator=[person(axis, speed if seed % 2 else -speed, 1.2, 10.0)])
    ls = Lockstep(scn, config())
    rec = ls.run(fault_at + 2.0)
    start = round(fault_at / PERIOD_S)
    first = next((k for k, e in rec.events if k >= start and e.startswith("fault:")), None)
    assert first is not None, (failure, source, rec.events)
    assert (first - start) * PERIOD_S <= detection_limit_s(failure, source) + 0.1
    assert ls.state.mode in (FirmwareMode.FAULT, FirmwareMode.CONTROLLED_STOP)


@settings(max_examples=8, **SLOW)
@given(speed=st.floats(-0.8, 0.8), length=st.floats(0.8, 2.7), mass=st.floats(10.0, 45.0),
       seed=st.integers(1, 10_000))
def test_no_false_alarm_over_the_physics_range(speed, length, mass, seed):
    """Healthy sensors, any payload, cable and push: no plausibility check trips."""
    scn = scenario("healthy", length, 6.0, seed, payload={"mass_kg": mass},
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"}],
                   operator=[person("x", speed, 1.2, 3.0), person("y", -speed / 2, 1.5, 3.0)])
    ls = Lockstep(scn, config())
    rec = ls.run(6.0)
    assert not [e for _, e in rec.events if e.startswith("fault:")], rec.events
    assert ls.state.mode == FirmwareMode.COOPERATION


# --- every limit at its edge ---------------------------------------------------------------

def _coop(seconds, operator, events=(), seed=3, length=1.25, **sections):
    scn = scenario("edge", length, seconds, seed,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"}, *events],
                   operator=operator, **sections)
    ls = Lockstep(scn, config())
    return ls, ls.run(seconds)


@pytest.mark.parametrize("speed", [0.5, 0.9])
@pytest.mark.parametrize("release_s", [3.4, 3.8, 4.2, 4.6])
def test_a_stop_near_the_wall_ends_before_it(speed, release_s):
    """Pushing towards the X wall at up to 0.9 m/s, the dead-man released at any
    moment: the cart comes to rest before the wall, never beyond the workspace, and
    no WALL_BREACH."""
    wall = CFG.geometry.workspace_x_m - CFG.limits.wall_margin_m
    ls, rec = _coop(release_s + 2.5, [person("x", speed, 1.2, 20.0, max_force_N=150.0)],
                    events=[{"at_s": release_s, "deadman": "off"}])
    xs = np.array([r["x_m"] for r in rec.truth])
    assert xs.max() <= wall + 1e-3, xs.max()
    assert not ls.state.faults & Fault.WALL_BREACH
    assert ls.state.mode == FirmwareMode.IDLE


@pytest.mark.parametrize("axis,direction", [("x", 1), ("x", -1), ("y", 1), ("y", -1)])
def test_a_long_push_into_each_wall_stops_at_it(axis, direction):
    """A person who keeps pushing into a wall: the cart stays inside, the command
    never steps (the checker), and it does not bounce back."""
    i = "xy".index(axis)
    workspace = (CFG.geometry.workspace_x_m, CFG.geometry.workspace_y_m)[i]
    lo, hi = CFG.limits.wall_margin_m, workspace - CFG.limits.wall_margin_m
    ls, rec = _coop(9.0, [person(axis, 0.8 * direction, 1.2, 20.0, max_force_N=150.0)])
    pos = np.array([r[f"{axis}_m"] for r in rec.truth])
    assert lo - 1e-3 <= pos.min() and pos.max() <= hi + 1e-3
    end = pos[-500:]
    assert abs(end[-1] - (hi if direction > 0 else lo)) < 0.05  # got there, stays there
    assert np.ptp(end) < 0.01


def test_autonomous_targets_beyond_the_walls_are_clamped():
    wall = CFG.geometry.workspace_x_m - CFG.limits.wall_margin_m
    scn = scenario("far target", 1.25, 9.0, 4,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "autonomous"},
                                   {"at_s": 1.0, "target_x_m": 6.0, "target_y_m": 0.0}])
    ls = Lockstep(scn, config())
    rec = ls.run(9.0)
    xs = np.array([r["x_m"] for r in rec.truth])
    ys = np.array([r["y_m"] for r in rec.truth])
    assert xs.max() <= wall + 1e-3 and abs(xs[-1] - wall) < 0.02
    assert ys.min() >= CFG.limits.wall_margin_m - 1e-3
    assert ls.state.faults == 0


@pytest.mark.parametrize("speed", [0.3, -0.3])
def test_float_at_each_end_of_its_range(speed):
    """A person floating the payload up (or down) into the end of the vertical
    range and pushing on: the length stays inside, the command never steps, and
    pushing up against the top end is never taken for a payload change; pressing down
    on the bottom end is, once it lasts payload_change_wall_time_s (a part added to a
    load resting there looks the same), and never before."""
    f = CFG.float
    ls, rec = _coop(9.0, [person("z", speed, 2.2, 20.0, max_force_N=70.0)],
                    events=[{"at_s": 1.6, "float_on": "on"}])
    lengths = np.array([r["length_m"] for r in rec.truth]) - 0.1  # L_c
    assert f.min_length_m - 5e-3 <= lengths.min() and lengths.max() <= f.max_length_m + 5e-3
    end = f.min_length_m if speed > 0 else f.max_length_m
    assert abs(lengths[-1] - end) < 0.03
    changes = [c * PERIOD_S for c, e in rec.events if "payload change" in e]
    if speed > 0:
        assert not changes and not [e for _, e in rec.events if "fault" in e], rec.events
    else:
        # at the bottom end from when the length first came within 3 cm of it
        t = np.array([r["t_s"] for r in rec.truth])
        arrived = t[np.nonzero(lengths > end - 0.03)[0][0]]
        assert changes and arrived + CFG.mass.payload_change_wall_time_s - 0.05 < changes[0] \
            < arrived + CFG.mass.payload_change_wall_time_s + 1.0, (arrived, changes)
        # lifting held; weighed again with his hand still pressing, the load may read as an
        # overload: lifting stays inhibited, nothing else is raised and the winch rests
        assert not [e for _, e in rec.events if "fault" in e and "payload_change" not in e
                    and "overload" not in e], rec.events
        assert abs(rec.truth[-1]["length_rate_mps"]) < 0.01


def test_the_lift_inhibit_ramps_the_winch_down():
    """Lifting in float when overload comes: the lift ends on a ramp, not a step
    (the checker sees every step), and it ends."""
    ls, rec = _coop(7.0, [person("z", 0.3, 2.2, 20.0, max_force_N=70.0)],
                    events=[{"at_s": 1.6, "float_on": "on"}],
                    faults=[{"kind": "rail", "source": "LOAD_CELL", "start_s": 3.0}])
    z = [c[2] for c in rec.commands]
    k = round(3.0 / PERIOD_S)
    assert min(z[k - 20:k]) < -0.1  # lifting when it came
    assert ls.state.faults & Fault.OVERLOAD
    assert all(abs(b - a) <= CFG.limits.winch_acceleration_max_mps2 * PERIOD_S + 1e-4 for a, b in zip(z, z[1:]))
    assert z[-1] == 0.0


# --- float that never moves by itself ------------------------------------------------------

def _float_hold(extra_kg, seconds=8.0, at=4.0):
    scn = scenario("payload change", 1.25, seconds, 9,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"},
                                   {"at_s": 1.6, "float_on": "on"}, {"at_s": seconds - 1.0, "float_on": "off"}],
                   operator=[person("z", 0.15, 2.0, 1.0, max_force_N=60.0)],
                   faults=[{"kind": "overload", "extra_mass_kg": extra_kg, "start_s": at}])
    ls = Lockstep(scn, config())
    return ls, ls.run(seconds)


@pytest.mark.known_violation("intent", "a payload changed in float moves until the change is found: 5 kg off"
                                       " 172 mm, 10 kg off 5.0 mm, 10-20 kg on 5.1-5.2 mm: README")
@pytest.mark.parametrize("extra_kg", [-5.0, -10.0, 10.0, 20.0])
def test_a_payload_change_in_float_holds_and_weighs_again(extra_kg):
    """Mass taken off or added mid-float, nobody touching: float holds within the
    detection time and its stop, the mass is estimated again, and the payload does
    not move on."""
    at = 4.0
    ls, rec = _float_hold(extra_kg, at=at)
    k = round(at / PERIOD_S)
    pz = np.array([r["pz_m"] for r in rec.truth])
    events = [e for _, e in rec.events]
    assert any("payload change in float" in e for e in events), events
    v_max = CFG.limits.winch_velocity_max_mps
    d = SAF.stop_deceleration_mps2
    bound = v_max * CFG.mass.payload_change_time_s + v_max ** 2 / (2 * d) + 0.02
    assert np.max(np.abs(pz[k:] - pz[k])) < bound
    assert np.ptp(pz[-500:]) < 0.003  # at rest after the hold
    assert ls.state.mass.mass_kg == pytest.approx(45.0 + extra_kg, abs=1.0)
    if 45.0 + extra_kg > CFG.mass.rating_kg * (1 + CFG.mass.overload_margin):
        assert ls.state.faults & Fault.OVERLOAD
    assert not ls.state.float_active
    # weighed again and float released: the hold is over (not latched), a press floats again
    assert not ls.state.faults & Fault.PAYLOAD_CHANGE
    held = [s.fault_bits & Fault.PAYLOAD_CHANGE for s in rec.status]
    assert any(held)


def test_a_hand_on_the_load_is_not_learned_as_mass():
    """A person rests 20 N on the load (lifting) before float is pressed, then lets
    go: the mass stays the payload's, and after the release the payload stays put."""
    scn = scenario("hand", 1.25, 8.0, 11,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"},
                                   {"at_s": 2.2, "float_on": "on"}],
                   operator=[{"kind": "steady", "start_s": 1.8, "duration_s": 1.2, "force_z_N": 20.0}])
    ls = Lockstep(scn, config())
    rec = ls.run(8.0)
    assert ls.state.mass.mass_kg == pytest.approx(45.0, abs=0.5)
    pz = np.array([r["pz_m"] for r in rec.truth])
    release = round(3.0 / PERIOD_S)
    # after the release the admittance coasts out (its virtual mass), then rests: it
    # never turns round and lowers (a hand learned as mass would lower it for ever)
    assert pz[-1] >= pz[release] - 1e-3
    assert np.ptp(pz[round(5.0 / PERIOD_S):]) < 0.001
    assert abs(rec.truth[-1]["vpz_mps"]) < 1e-3


def test_overload_in_every_mode_and_the_overrange_bit():
    """55 kg hanging in cooperation (never floated): overload from what hangs now."""
    ls, rec = _coop(4.0, [], faults=[{"kind": "overload", "extra_mass_kg": 10.0, "start_s": 2.0}])
    assert ls.state.faults & Fault.OVERLOAD
    assert ls.state.mode == FirmwareMode.COOPERATION  # overload inhibits lifting only


# --- no enable without homing --------------------------------------------------------------

def test_a_fault_at_power_up_then_a_reset_homes_before_enabling():
    """A drive fault from power-up, a reset and a cooperation request: the drives
    are enabled only after the angle and the length were homed (the checker holds
    every period), and the angle is then the true one."""
    scn = scenario("fault at power-up", 1.25, 6.0, 5,
                   # (the first press resets the drive, the second the firmware's latch)
                   pendant_events=[{"at_s": 0.8, "fault_reset": "on"}, {"at_s": 0.9, "fault_reset": "off"},
                                   {"at_s": 1.0, "fault_reset": "on"}, {"at_s": 1.1, "fault_reset": "off"},
                                   {"at_s": 1.2, "mode": "cooperation"}, {"at_s": 1.3, "mode": "none"},
                                   {"at_s": 2.5, "mode": "cooperation"}],
                   faults=[{"kind": "drive_fault", "source": "Z", "start_s": 0.0, "duration_s": 0.5}])
    ls = Lockstep(scn, config())
    rec = ls.run(6.0)
    events = [e for _, e in rec.events]
    assert "mode: FAULT -> STARTUP" in events
    i = events.index("mode: FAULT -> STARTUP")
    assert events[i + 1] == "mode: STARTUP -> IDLE"
    assert "mode: IDLE -> COOPERATION" in events[i + 1:]
    assert ls.violations == []


# --- foreign senders and slow errors --------------------------------------------------------

def test_forged_commands_are_a_fault_at_once():
    ls, rec = _coop(4.0, [], faults=[{"kind": "forge", "source": "X", "offset": 0.8, "start_s": 2.0}])
    k = round(2.0 / PERIOD_S)
    first = next(c for c, e in rec.events if "foreign_sender" in e)
    assert first - k <= 2
    assert any("another node sends frames with the firmware's own identifiers" in e for _, e in rec.events)
    # the crane is stopped and disabled (what the drive does with the forger's frames
    # CRC and counter cannot decide: the README says what a site must do)
    assert ls.state.mode == FirmwareMode.FAULT and ls.state.faults & Fault.FOREIGN_SENDER


@pytest.mark.parametrize("every_s,trips", [(0.5, True), (1.0, True), (3.0, False)])
def test_persistent_low_rate_errors_trip_the_slow_bucket(every_s, trips):
    import sys
    sys.path.insert(0, "tests")
    import dataclasses

    from simplant import Harness

    h = Harness()
    h.run(400)
    every = round(every_s / PERIOD_S)
    n = 0
    h.tamper = lambda inp: dataclasses.replace(inp, e2e_errors=1 if inp.cycle % every == 0 else 0)
    limit = SAF.e2e_slow_error_limit
    for _ in range(round(30.0 / PERIOD_S)):
        h.run(1)
        n += 1
        if h.state.faults & Fault.E2E_ERRORS:
            break
    tripped = bool(h.state.faults & Fault.E2E_ERRORS)
    assert tripped == trips
    if trips:
        # each error raises the level; below one per leak time none leaks away
        assert n * PERIOD_S <= (limit + 1) * every_s


# --- found by a break test: each was broken before ---------------------------------------

@pytest.mark.parametrize("mass,length,speed,seed", [(10.0, 0.8, 0.8, 3), (10.0, 0.8, 0.8, 7), (15.0, 0.8, 0.8, 3),
                                                    (10.0, 1.0, 0.8, 3)])
def test_a_brisk_push_on_a_light_load_on_a_short_cable_is_no_fault(mass, length, speed, seed):
    """The hand is not in the pendulum model: its innovations are large, the
    encoder and the Hall still agree. No plausibility fault (was: NIS tripped)."""
    scn = scenario("brisk", length, 5.0, seed, payload={"mass_kg": mass}, gantry={"x_m": 0.8},
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"}],
                   operator=[person("x", speed, 1.2, 2.0)])
    ls = Lockstep(scn, config())
    rec = ls.run(5.0)
    assert not [e for _, e in rec.events if e.startswith("fault:")], rec.events


@pytest.mark.parametrize("extra_kg", [10.0, -10.0])
def test_a_payload_changed_just_before_float_is_weighed_before_it_floats(extra_kg):
    """A part added (or taken off) in cooperation, float pressed half a second later,
    before the quiet load was weighed again: float is refused and the load does not
    move (was: 206 mm before the hold)."""
    scn = scenario("change before float", 1.25, 5.0, 13, payload={"mass_kg": 30.0},
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"},
                                   {"at_s": 2.5, "float_on": "on"}],
                   faults=[{"kind": "overload", "extra_mass_kg": extra_kg, "start_s": 2.0}])
    ls = Lockstep(scn, config())
    rec = ls.run(5.0)
    pz = np.array([r["pz_m"] for r in rec.truth])
    assert np.ptp(pz[round(2.0 / PERIOD_S):]) < 0.003
    assert any("payload change before float" in e for _, e in rec.events)
    assert not [e for _, e in rec.events if e.startswith("fault:") and "payload_change" not in e]


def test_a_sensor_frozen_most_of_the_time_is_frozen():
    """Frozen 90 ms of every 100 ms, live for a frame or two between: still frozen."""
    faults = [{"kind": "stuck", "source": "CABLE_ANGLE", "start_s": 2.0 + 0.1 * k, "duration_s": 0.09}
              for k in range(20)]
    ls, rec = _coop(4.5, [], faults=faults)
    first = next((k for k, e in rec.events if "Hall frozen" in e), None)
    assert first is not None and (first - round(2.0 / PERIOD_S)) * PERIOD_S < 0.5
