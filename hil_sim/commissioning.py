"""Commissioning in the simulator: ``crane-calibrate``'s measurement, the way a site does it.

The simulator runs with nobody sending commands (the firmware idle: every
drive stays disabled, its brake holds the cart): the payload hangs still for
the still phase, then a person swings it by hand, an impulse in x and one in y,
for the swing phase. The frames the nodes answer each SYNC with are decoded
and fed to the same ``firmware.calibrate.Calibrator`` the tool uses; the
tape length is the simulator's true cable length (pivot to attachment).

    calibrate_in_sim(scenario_or_sensors, seed) -> config overrides

``cached_overrides`` keeps one result per sensor specification and seed, so
the experiments pay for it once per process (about 2 s: ``python -m
hil_sim.commissioning`` measures it).
"""
from __future__ import annotations

import copy
import functools
import math
import sys
import time

from drivers.codec import Codec
from drivers.dbc import PERIOD_S
from drivers.receiver import Receiver
from firmware.calibrate import CalibrationResult, CalibrationSettings, Calibrator
from firmware.units import DEG, G

from . import scenario as scmod
from .sim import Simulator

#: the swing a person gives the payload, in each axis
SWING_DEG = 4.0
PUSH_S = 0.2
#: the still phase's length in the simulator: shorter than a site's (its payload
#: hangs perfectly still from the start), long enough for the offset (noise 0.3 deg
#: over 1500 samples: 0.008 deg)
STILL_S = 3.0
SWING_S = 6.0
#: the seed the experiments commission with (a site commissions once)
COMMISSIONING_SEED = 7


def _sections(spec) -> tuple[scmod.AngleSensorSection, scmod.WinchSensorSection, dict, scmod.AccelerometerSection]:
    """(angle sensor, winch sensor, payload, accelerometer) of a Scenario, or of sensor
    sections given alone (the datasheet accelerometer then)."""
    if isinstance(spec, scmod.Scenario):
        p = spec.payload
        return spec.angle_sensor, spec.winch_sensor, {"mass_kg": p.mass_kg, "cable_length_m": p.cable_length_m,
                                                      "cm_offset_m": p.cm_offset_m}, spec.accelerometer
    if isinstance(spec, scmod.AngleSensorSection):
        return spec, scmod.WinchSensorSection(), {}, scmod.AccelerometerSection()
    angle, winch, *accel = spec
    return angle, winch, {}, (accel[0] if accel else scmod.AccelerometerSection())


def commissioning_scenario(angle: scmod.AngleSensorSection, winch: scmod.WinchSensorSection, seed: int,
                           payload: dict | None = None, still_s: float = STILL_S,
                           swing_s: float = SWING_S, swing_deg: tuple[float, float] = (SWING_DEG, SWING_DEG),
                           accel: scmod.AccelerometerSection | None = None) -> scmod.Scenario:
    """The payload still for ``still_s``, then a push in x and one in y, of about
    ``swing_deg`` of swing each (the impulse m v of a pendulum's peak speed at that angle)."""
    defaults = scmod.PayloadSection()
    p = {"mass_kg": defaults.mass_kg, "cable_length_m": defaults.cable_length_m,
         "cm_offset_m": defaults.cm_offset_m, **(payload or {})}
    lp = p["cable_length_m"] + p["cm_offset_m"]
    fx, fy = (p["mass_kg"] * a * DEG * math.sqrt(G * lp) / PUSH_S for a in swing_deg)
    push_at = still_s + 0.3
    data = {"run": {"name": "commissioning", "duration_s": still_s + swing_s + 1.0, "seed": seed},
            "payload": p, "pendant": {"deadman": False, "mode": "none"},
            "angle_sensor": {f.name: getattr(angle, f.name) for f in angle.__dataclass_fields__.values()},
            "winch_sensor": {f.name: getattr(winch, f.name) for f in winch.__dataclass_fields__.values()},
            "accelerometer": {f.name: getattr(accel, f.name) for f in accel.__dataclass_fields__.values()}
            if accel is not None else {},
            "operator": [{"kind": "impulse", "start_s": push_at, "duration_s": PUSH_S, "force_x_N": fx},
                         {"kind": "impulse", "start_s": push_at + 0.6, "duration_s": PUSH_S, "force_y_N": fy}]}
    return scmod.from_dict(data, "commissioning")


def run_calibration(spec, seed: int = COMMISSIONING_SEED, still_s: float = STILL_S, swing_s: float = SWING_S,
                    tape: bool = True, swing_deg: tuple[float, float] = (SWING_DEG, SWING_DEG)) -> CalibrationResult:
    """The calibration measured on the simulator's frames; ``spec`` a Scenario (its
    sensors and payload), an AngleSensorSection, or (angle, winch) sensor sections."""
    angle, winch, payload, accel = _sections(spec)
    scn = commissioning_scenario(angle, winch, seed, payload, still_s, swing_s, swing_deg, accel)
    codec = Codec()
    sim = Simulator(scn, codec)
    receiver = Receiver(codec, {"CABLE_ANGLE": 5, "WINCH_SENSOR": 5, "ACCELEROMETER": 5})
    tape_m = scn.payload.cable_length_m if tape else None
    cal = Calibrator(CalibrationSettings(still_s=still_s, swing_s=swing_s, tape_length_m=tape_m))
    limit = round((still_s + swing_s + 1.0) / PERIOD_S)
    for _ in range(limit):
        for msg in sim.period():
            receiver.feed(msg)
        fresh = {name: receiver[name].latest for name in ("CABLE_ANGLE", "WINCH_SENSOR", "ACCELEROMETER")
                 if receiver[name].fresh}
        receiver.tick()
        if cal.add(fresh.get("CABLE_ANGLE"), fresh.get("WINCH_SENSOR"), fresh.get("ACCELEROMETER")) == "done":
            return cal.result
    raise RuntimeError(f"commissioning in the simulator did not finish: {cal.phase}; {cal.events}")


def calibrate_in_sim(spec, seed: int = COMMISSIONING_SEED) -> dict:
    """The configuration overrides a site's commissioning would write (nested dict)."""
    result = run_calibration(spec, seed)
    if not result.ok:
        raise RuntimeError("commissioning in the simulator failed: " + "; ".join(result.problems))
    return result.overrides()


@functools.lru_cache(maxsize=32)
def _cached(angle: scmod.AngleSensorSection, winch: scmod.WinchSensorSection,
            accel: scmod.AccelerometerSection, seed: int) -> dict:
    return calibrate_in_sim((angle, winch, accel), seed)


def cached_overrides(spec=None, seed: int = COMMISSIONING_SEED) -> dict:
    """``calibrate_in_sim`` once per sensor specification and seed (the datasheet sensors
    when ``spec`` is None); the payload is the shipped scenario's (a site commissions once,
    with its test load). A copy: the cached result stays as it was measured."""
    angle, winch, _, accel = _sections(spec) if spec is not None else (
        scmod.AngleSensorSection(), scmod.WinchSensorSection(), {}, scmod.AccelerometerSection())
    return copy.deepcopy(_cached(angle, winch, accel, seed))


def main() -> int:
    """Measure: the calibration of the datasheet sensors over a few seeds, with its time."""
    truth = scmod.AngleSensorSection()
    for seed in (1, 2, 3, 4, 5):
        t0 = time.perf_counter()
        r = run_calibration(truth, seed)
        dt = time.perf_counter() - t0
        x, y = r.axes
        print(f"seed {seed}: {dt:.2f} s; offset error x {(x.hall_offset_rad - truth.hall_offset1_rad) / DEG:+.4f} deg, "
              f"y {(y.hall_offset_rad - truth.hall_offset2_rad) / DEG:+.4f} deg; gain error x "
              f"{x.hall_gain - truth.hall_gain1:+.4f}, y {y.hall_gain - truth.hall_gain2:+.4f}; residual "
              f"{x.residual_rad / DEG:.3f}/{y.residual_rad / DEG:.3f} deg; length offset error "
              f"{(r.length_offset_m - scmod.WinchSensorSection().hall_offset_m) * 1e3:+.3f} mm; peaks "
              f"{x.peak_rad / DEG:.1f}/{y.peak_rad / DEG:.1f} deg; accelerometer {r.accel_axial_gain:.4f} g still "
              f"(its gain {scmod.AccelerometerSection().gain_z:g}); problems {list(r.problems)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
