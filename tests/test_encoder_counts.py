"""Counts lost or gained by a cable angle encoder (SPEC 14.1 and 14.3): a jump of a few counts
is an offset the force observers read as a push (one count, 0.09 deg, is 0.69 N on 45 kg), the
encoder's zero follows the Hall only over zero_track_time_s, and the disagreement monitor's 2
deg are 22 counts. Untouched, 4 counts walked 45 kg on 1.6 m 230 mm with no fault (helper-27's
break test). The encoder less the Hall averaged over pair_offset_time_s is the check."""
import math

import pytest

from hil_sim.experiments import common
from hil_sim.lockstep import Lockstep
from hil_sim.sensors import COUNT_RAD as COUNT

DT = 0.002


def _untouched(mass_kg, length_m, fault, seconds=7.0, seed=3):
    scn = common.scenario("encoder", length_m, seconds, seed, payload={"mass_kg": mass_kg}, gantry={"x_m": 1.65},
                          operator=[], pendant_events=[{"at_s": 0.8, "mode": "cooperation"}],
                          faults=[{"source": "CABLE_ANGLE", "start_s": 3.0, **fault}])
    ls = Lockstep(scn, common.config({"cooperation": {"law": "intent"}}))
    rec = ls.run(seconds)
    px = [r["px_m"] for r in rec.truth]
    start = px[round(1.3 / DT)]
    faults = [(k * DT, e) for k, e in rec.events if e.startswith("fault:")]
    return faults, max(abs(p - start) for p in px[round(1.3 / DT):]), ls


@pytest.mark.parametrize("counts", [4, -4, 10])
def test_counts_lost_or_gained_are_a_fault_before_the_payload_walks(counts):
    faults, moved, ls = _untouched(45.0, 1.6, {"kind": "encoder_counts", "offset": counts * COUNT})
    assert faults, "no fault"
    t, text = faults[0]
    assert "implausible_physics" in text and "off the Hall" in text
    assert 3.0 < t < 3.0 + 0.6  # 4 counts: 0.35 s; 10: 0.1 s
    assert moved < 0.015  # (230 mm for 4 counts without the check)
    assert not ls.violations


@pytest.mark.known_violation("intent", "a slip of 2 counts a second walks 45 kg on 1.6 m 5 mm before its"
                                       " fault (1.82 s): README")
def test_a_slipping_encoder_is_a_fault():
    faults, moved, _ = _untouched(45.0, 1.6, {"kind": "encoder_slip", "drift_per_s": -2 * COUNT})
    assert faults and "off the Hall" in faults[0][1]
    # 2 counts a second: 0.18 deg/s, the mean 0.2 deg after about 1.1 s and its 0.5 s lag (1.82 s)
    assert 3.0 < faults[0][0] < 3.0 + 2.2
    assert moved < 0.015  # (816 mm without the check, a count every 0.5 s)


@pytest.mark.known_violation("intent", "2 counts are below the encoder check and walk 45 kg 7.9 mm: README")
def test_two_counts_are_below_the_check_and_move_a_few_millimetres():
    """The limit (0.2 deg) is above 2 counts (0.18): they read as 1.4 N on 45 kg, past the 1 N
    deadband, until the encoder's zero has followed the Hall back; the payload moves a few
    millimetres (7.9 mm on this seed), no fault."""
    faults, moved, _ = _untouched(45.0, 1.6, {"kind": "encoder_counts", "offset": 2 * COUNT}, seconds=12.0)
    assert not faults
    assert moved < 0.012


def test_a_small_hall_step_is_a_fault_too():
    """The same mean sees a Hall offset step too small for the disagreement monitor (0.3 deg
    against its 2 deg), which the encoder's zero would otherwise follow, walking the payload."""
    faults, moved, _ = _untouched(45.0, 1.6, {"kind": "offset", "offset": math.radians(0.3)})
    assert faults and "off the Hall" in faults[0][1]
    assert faults[0][0] < 3.0 + 0.6
    assert moved < 0.015
