"""Benchmark: the simulator's work per 2 ms period (make bench-sim).

Physics (RK4 sub-steps, constraint), drives, sensors and the frames of every
node packed with counter and CRC: ``Simulator.period``. It runs in lockstep
with the firmware's cycle in process (so the drives are enabled and moving,
an operator pushing and lifting), and only the simulator's part is timed.
"""
import argparse
import gc
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import summary_us, write_result  # noqa: E402

from hil_sim import scenario  # noqa: E402
from hil_sim.experiments import common  # noqa: E402
from hil_sim.lockstep import Lockstep  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated time")
    parser.add_argument("--out", default="build/bench/sim.json")
    parser.add_argument("--rigid", action="store_true", help="the rigid cable ([rope] elastic = false)")
    args = parser.parse_args(argv)
    sc = scenario.from_dict({
        "rope": {"elastic": not args.rigid},
        "run": {"duration_s": args.seconds},
        "pendant_events": [{"at_s": 0.8, "mode": "cooperation"}, {"at_s": 2.0, "float_on": "on"}],
        # a person holding the payload through a compliant arm, as E5 and the HIL float
        # case have him (a force source 0.15 s late has no margin against any admittance)
        "operator": [{"kind": "arm", "start_s": 3.0 + 10 * k, "duration_s": 4.0, "delay_s": 0.15,
                      "speed_x_mps": 0.3 if k % 2 else -0.3, "speed_z_mps": 0.1 if k % 2 else -0.1}
                     for k in range(int(args.seconds / 10))]})
    # commissioned as a site runs it (crane-calibrate's result on these sensors): the
    # shipped law by intent refuses cooperation on an angle zero never measured
    ls = Lockstep(sc, common.config(sensors=sc))
    period = ls.sim.period
    times = []

    def timed():
        t0 = time.perf_counter_ns()
        out = period()
        times.append((time.perf_counter_ns() - t0) / 1000)
        return out
    ls.sim.period = timed
    gc.collect()
    rec = ls.run(args.seconds, every=1000)
    write_result({"periods": len(times), **summary_us(times), "substeps": ls.sim.substeps, "rigid": args.rigid,
                  "frames_sent": ls.sim.frames_sent, "firmware_faults": ls.state.faults,
                  "firmware_events": [e for _, e in rec.events if not e.startswith("mode:")][:10]}, args.out)
    return 0 if ls.state.faults == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
