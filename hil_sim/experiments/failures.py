"""The failure matrix (SPEC 14.3): every failure of every source, in every mode.

Each case runs the firmware against the simulator in lockstep: a mode with the
crane moving (a person pushing in cooperation, an autonomous move, a person
lifting in float), then at ``FAULT_AT_S`` one failure of one source. It
measures how long the firmware takes to raise a fault (or, for a payload
change, to hold), what the fault was, how far the payload moved after the
detection, and whether it came to rest. ``python -m hil_sim.experiments.failures``
prints the table the README carries and writes ``build/bench/failures.json``.

A failure the physics cannot show is not a failure the firmware can detect:
a frozen drive of an axis at rest reports what a healthy one would, and so does
a frozen pendant. Those cases are listed as "harmless while at rest" and
checked for what matters: nothing moves by itself.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from drivers.dbc import PERIOD_S
from drivers.frames import FirmwareMode
from hil_sim.lockstep import Lockstep
from hil_sim.sensors import COUNT_RAD

from .cases import COOPERATION_AT_S, person
from .common import config, scenario

FAULT_AT_S = 2.5
RUN_AFTER_S = 2.0
PAYLOAD_LENGTH_M = 1.25

#: the crane busy in each mode when the failure comes
MODES = {
    "cooperation": {
        "pendant_events": [{"at_s": COOPERATION_AT_S, "mode": "cooperation"}],
        "operator": [person("x", 0.3, 1.5, 10.0), person("y", -0.15, 1.5, 10.0)],
    },
    "autonomous": {
        "pendant_events": [{"at_s": COOPERATION_AT_S, "mode": "autonomous"},
                           {"at_s": 1.5, "target_x_m": 2.6, "target_y_m": 0.6}],
    },
    "float": {
        "pendant_events": [{"at_s": COOPERATION_AT_S, "mode": "cooperation"}, {"at_s": 1.6, "float_on": "on"}],
        "operator": [person("z", 0.2, 2.2, 10.0, max_force_N=60.0)],
    },
}

SENSORS = ("CABLE_ANGLE", "WINCH_SENSOR", "LOAD_CELL", "ACCELEROMETER")
DRIVES = ("DRIVE_X_STATUS", "DRIVE_Y_STATUS", "DRIVE_Z_STATUS")
ALL_SOURCES = (*SENSORS, *DRIVES, "PENDANT")

#: per failure: the fault table entry the simulator injects, and the sources it applies to
FAILURES = {
    "dropout": ({"kind": "drop"}, ALL_SOURCES),
    "frozen": ({"kind": "stuck"}, (*SENSORS, *DRIVES)),
    "drift": ({"kind": "drift"}, SENSORS),
    "rail": ({"kind": "rail"}, (*SENSORS, *DRIVES)),
    "offset step": ({"kind": "offset"}, (*SENSORS, *DRIVES)),
    "noise burst": ({"kind": "noise"}, (*SENSORS, *DRIVES)),
    "old frames": ({"kind": "old", "delay_cycles": 5}, ALL_SOURCES),
    "drive not following": ({"kind": "drive_stall"}, ("X", "Y", "Z")),
    # the theta1 encoder losing 4 counts at once (0.36 deg, 2.8 N on 45 kg), or 4 a second
    "encoder counts lost": ({"kind": "encoder_counts", "offset": -4 * COUNT_RAD}, ("CABLE_ANGLE",)),
    "encoder slipping": ({"kind": "encoder_slip", "drift_per_s": -4 * COUNT_RAD}, ("CABLE_ANGLE",)),
}

#: failure sizes by source: what a broken sensor does (far beyond its noise,
#: far below what a limit alone would catch)
SIZES = {
    "CABLE_ANGLE": {"drift_per_s": 0.05, "offset": 0.035, "noise": 0.05},
    "WINCH_SENSOR": {"drift_per_s": 0.1, "offset": 0.15, "noise": 0.1},
    "LOAD_CELL": {"drift_per_s": 200.0, "offset": 200.0, "noise": 150.0},
    "ACCELEROMETER": {"drift_per_s": 10.0, "offset": 4.0, "noise": 4.0},
    "DRIVE_X_STATUS": {"offset": 0.05, "noise": 0.02},
    "DRIVE_Y_STATUS": {"offset": 0.05, "noise": 0.02},
    "DRIVE_Z_STATUS": {"offset": 0.1, "noise": 0.05},
}


#: the cases physics cannot show: the axis is at rest in that mode, so a frozen
#: status or a jammed drive reports what a healthy one would (and nothing moves)
AT_REST = {("frozen", "DRIVE_Z_STATUS", "cooperation"), ("frozen", "DRIVE_Z_STATUS", "autonomous"),
           ("frozen", "DRIVE_X_STATUS", "float"), ("frozen", "DRIVE_Y_STATUS", "float"),
           ("drive not following", "Z", "cooperation"), ("drive not following", "Z", "autonomous"),
           ("drive not following", "X", "float"), ("drive not following", "Y", "float")}


@dataclass
class Outcome:
    failure: str
    source: str
    mode: str
    detected_s: float | None      # from the failure to the first fault (or hold); None: never
    fault: str                    # what was raised
    moved_after_m: float          # payload travel from the detection to the end of the run
    at_rest: bool                 # every axis at rest at the end
    winch_at_rest: bool           # the winch at rest at the end (what a lift inhibit must give)
    mode_at_end: str
    violations: int               # SPEC 14 invariants broken by the firmware's commands


def case_scenario(failure: str, source: str, mode: str, seed: int = 21):
    entry, _ = FAILURES[failure]
    fault = {**entry, "source": source, "start_s": FAULT_AT_S}
    fault.update({k: v for k, v in SIZES.get(source, {}).items()
                  if k in ("drift_per_s", "offset", "noise") and k not in entry})
    return scenario(f"{failure} {source} {mode}", PAYLOAD_LENGTH_M, FAULT_AT_S + RUN_AFTER_S, seed,
                    faults=[fault], **MODES[mode])


def run_case(failure: str, source: str, mode: str, seed: int = 21) -> tuple[Outcome, Lockstep]:
    ls = Lockstep(case_scenario(failure, source, mode, seed), config())
    rec = ls.run(FAULT_AT_S + RUN_AFTER_S)
    start = round(FAULT_AT_S / PERIOD_S)
    first = next(((k, e) for k, e in rec.events if k >= start and (e.startswith("fault:") or "payload change" in e)),
                 None)
    pos = np.array([[r["px_m"], r["py_m"], r["pz_m"]] for r in rec.truth])
    moved = 0.0
    if first is not None:
        k = min(first[0], len(pos) - 1)
        moved = float(np.max(np.linalg.norm(pos[k:] - pos[k], axis=1)))
    last = rec.truth[-1]
    at_rest = max(abs(last["vx_mps"]), abs(last["vy_mps"]), abs(last["length_rate_mps"])) < 0.01
    return Outcome(failure, source, mode, None if first is None else (first[0] - start) * PERIOD_S,
                   "" if first is None else first[1], moved, at_rest, abs(last["length_rate_mps"]) < 0.01,
                   FirmwareMode(ls.state.mode).name,
                   len(ls.violations)), ls


def all_cases(modes=tuple(MODES)) -> list[tuple[str, str, str]]:
    return [(f, src, m) for f, (_, sources) in FAILURES.items() for src in sources for m in modes]


def table(outcomes: list[Outcome]) -> list[str]:
    """Markdown: failure x source -> the slowest detection over the modes, and the fault."""
    rows = ["| failure | source | detection (worst over the modes) | raised | payload travel after it |",
            "|---|---|---|---|---|"]
    keyed: dict[tuple[str, str], list[Outcome]] = {}
    for o in outcomes:
        keyed.setdefault((o.failure, o.source), []).append(o)
    for (failure, source), group in keyed.items():
        moving = [o for o in group if (o.failure, o.source, o.mode) not in AT_REST]
        seen = [o.detected_s for o in moving if o.detected_s is not None]
        worst = f"{max(seen) * 1e3:.0f} ms" if seen else "none"
        missed = [o.mode for o in moving if o.detected_s is None]
        if missed and seen:  # (the worst of the others is not the worst: say where it is never seen)
            worst += f", never in {', '.join(missed)}"
        if len(moving) < len(group):
            rest = ", ".join(o.mode for o in group if o not in moving)
            worst += f" (axis at rest in {rest}: harmless there)"
        faults = sorted({o.fault.split(" (")[0].removeprefix("fault: ") for o in group if o.fault})
        travel = max(o.moved_after_m for o in group)
        rows.append(f"| {failure} | {source} | {worst} | {'; '.join(faults)} | {travel * 1e3:.0f} mm |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil_sim.experiments.failures", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="build/bench/failures.json")
    args = ap.parse_args(argv)
    outcomes = []
    for failure, source, mode in all_cases():
        o, _ = run_case(failure, source, mode)
        outcomes.append(o)
        t = "never" if o.detected_s is None else f"{o.detected_s * 1e3:6.0f} ms"
        print(f"{failure:20} {source:15} {mode:12} {t:>9}  moved {o.moved_after_m * 1e3:5.0f} mm  "
              f"{o.mode_at_end:15} {o.fault[:70]}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps([asdict(o) for o in outcomes], indent=1))
    print("\n".join(table(outcomes)))
    bad = [o for o in outcomes if o.violations]
    if bad:
        print(f"invariants broken in {len(bad)} cases", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
