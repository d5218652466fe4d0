"""Benchmark: one whole firmware ``step`` on realistic inputs (make bench-cycle).

The cycle runs closed around the simplified plant of the tests, in cooperation
with float mode on (both Kalman filters, horizontal and vertical controllers,
the three acceleration estimates and the mass estimator all active) while a
scripted operator pushes and lifts. Only ``step`` is timed. The garbage
collector is kept out of the timed region, as the live loop keeps it out of
the cycle; a collection runs between cycles every 1000.
"""
import argparse
import dataclasses
import gc
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import summary_us, write_result  # noqa: E402
from simplant import Harness  # noqa: E402

from drivers.dbc import PERIOD_S  # noqa: E402
from drivers.frames import FirmwareMode, ModeRequest  # noqa: E402
from firmware.cycle import step  # noqa: E402

DEG = math.pi / 180


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cycles", type=int, default=120_000)
    parser.add_argument("--out", default="build/bench/cycle.json")
    args = parser.parse_args(argv)
    h = Harness(length_m=1.25, mass_kg=45.0)
    h.start(ModeRequest.COOPERATION)
    h.run(500)
    h.plant.float_request = True

    c0 = h.plant.cycle

    def operator(inp):
        t = (inp.cycle - c0) * PERIOD_S  # from zero: a measured angle never jumps (its innovation)
        push = 2.0 * DEG * math.sin(0.4 * t)
        lift = 20.0 * math.sin(0.25 * t)
        return dataclasses.replace(
            inp,
            cable_angle=dataclasses.replace(inp.cable_angle,
                                            theta1_enc_rad=inp.cable_angle.theta1_enc_rad + push,
                                            theta1_hall_rad=inp.cable_angle.theta1_hall_rad + push),
            load_cell=dataclasses.replace(inp.load_cell, tension_N=inp.load_cell.tension_N - lift))

    state, cfg, plant = h.state, h.config, h.plant
    times_us = []
    clock = time.perf_counter_ns
    gc.collect()
    gc.disable()
    for k in range(args.cycles):
        inputs = operator(plant.inputs())
        t0 = clock()
        state, out = step(state, inputs, cfg)
        times_us.append((clock() - t0) / 1000)
        plant.step(tuple(c.target_velocity_mps for c in out.commands), PERIOD_S)
        if k % 1000 == 999:
            gc.collect()
    gc.enable()
    if state.mode != FirmwareMode.COOPERATION or not state.float_active or state.faults:
        print(f"bench-cycle: the scenario left its path (mode {state.mode!r}, faults {state.faults})",
              file=sys.stderr)
        return 1
    write_result({"cycles": args.cycles, **summary_us(times_us), "kalman_model": cfg.kalman.model,
                  "float_active": True}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
