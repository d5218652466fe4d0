"""Benchmark: firmware and simulator in real time at 500 Hz for 60 s, two processes
on the best bus of the machine (make bench-realtime)."""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import write_result  # noqa: E402

from drivers import netns  # noqa: E402
from drivers.dbc import PERIOD_S  # noqa: E402
from hil_sim.bench import run_pair_on  # noqa: E402

DATA = Path(__file__).resolve().parent.parent / "data"
SCENARIO = DATA / "scenarios" / "bench_realtime.toml"
CONFIG = DATA / "realtime_firmware.toml"  # SCHED_FIFO 80 and locked memory, as deployed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="build/bench/realtime.json")
    parser.add_argument("--work", default="build/bench/realtime-run")
    args = parser.parse_args(argv)
    how, why = netns.best_bus()
    print(f"bench-realtime: {why}", flush=True)
    work = Path(args.work)
    if how == "virtual":
        print("bench-realtime: needs two processes on a bus (vcan0, or root for a namespace)", file=sys.stderr)
        return 2
    r = run_pair_on(how, str(SCENARIO), work, "crane-rt", config=str(CONFIG), sim_priority=79)
    s = r.stats
    if not s:
        print(f"bench-realtime: the firmware left no statistics:\n{r.firmware_out[-2000:]}", file=sys.stderr)
        return 1
    write_result(result_keys(r), args.out)
    return 0


def result_keys(r) -> dict:
    """What realtime.json (and soak.json) say of a run."""
    s = r.stats
    refused = [line for line in r.firmware_out.splitlines() + r.sim_out.splitlines() if "refused" in line]
    out = {"bus": r.bus, "sched_fifo": not refused, "firmware_priority": 80, "simulator_priority": 79,
           "seconds": round(s["cycles"] * PERIOD_S, 1), "cycles": s["cycles"], "missed_cycles": s["missed_cycles"],
           "overruns": s["overruns"], "late_frames": s.get("late_frames", 0)}
    for name in ("jitter", "latency", "reaction", "data_age", "compute"):
        for q in ("p50", "p99", "max"):
            out[f"{name}_{q}_us"] = s[f"{name}_{q}_us"]
    out["firmware_faults"] = s["faults"]
    out["refused"] = refused
    return out


if __name__ == "__main__":
    sys.exit(main())
