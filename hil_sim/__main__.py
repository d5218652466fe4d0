"""python -m hil_sim --scenario FILE [bus arguments]: the simulator process.

Emulates the drives, the gantry, cable and payload, the sensors and the
operator on the bus. With --clock lockstep it advances one period per
SYNC received (deterministic, as fast as the bus allows); with --clock
realtime it advances on its own 500 Hz clock and answers every SYNC with the
state of the moment. The truth (every state, the operator's force, the mass)
goes to --truth as CSV, never onto the bus; --frames logs every frame sent.
"""
from __future__ import annotations

import argparse
import signal
import sys

from drivers.bus import BusConfig, BusUnavailable, add_bus_arguments, bus_from_arguments, open_bus
from drivers.cli import ArgumentParser, int_in, output_file, output_trace, positive_number
from drivers.schema import ConfigError
from drivers.tracelog import TraceError, TraceWriter
from firmware import realtime

from . import scenario as scenario_mod
from .runner import TruthWriter, run
from .sim import Simulator


def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m hil_sim", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", required=True,
                        help="scenario TOML file, or the name of a shipped one: "
                             + ", ".join(p.stem for p in scenario_mod.shipped()))
    add_bus_arguments(parser)
    parser.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--duration", type=positive_number, help="seconds (default: the scenario's)")
    parser.add_argument("--truth", type=output_file, help="write the true state of every period to this CSV")
    parser.add_argument("--frames", type=output_trace, help="log every frame sent and every one received but SYNC "
                                                            "(suffix picks the format)")
    parser.add_argument("--realtime-priority", type=int_in(0, 99), default=0,
                        help="run under SCHED_FIFO at this priority, 1 to 99; 0 (the default): the normal "
                             "scheduler (the bench: one below the firmware's)")
    parser.add_argument("--idle-timeout", type=positive_number, default=10.0,
                        help="lockstep: give up after this long without a SYNC (default 10 s; the "
                             "first SYNC is awaited at least 60 s, a bus master may be slow to start)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        sc = scenario_mod.load(args.scenario)
    except ConfigError as exc:
        print(f"hil_sim: {exc}", file=sys.stderr)
        return 2
    try:
        port = open_bus(bus_from_arguments(args, BusConfig()))
    except BusUnavailable as exc:
        print(f"hil_sim: {exc}", file=sys.stderr)
        return 2
    if args.realtime_priority:
        for problem in realtime.apply(args.realtime_priority, -1, True):
            print(f"hil_sim: {problem}", file=sys.stderr)
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stopping.append(True))
    sim = Simulator(sc)
    try:  # (both checked by their argument types: this is what is left, a race)
        truth = TruthWriter(args.truth)
        frames = TraceWriter(args.frames) if args.frames else None
    except (OSError, TraceError) as exc:
        port.close()
        print(f"hil_sim: cannot write {getattr(exc, 'filename', None) or args.frames}: "
              f"{getattr(exc, 'strerror', None) or exc}", file=sys.stderr)
        return 2
    print(f"hil_sim: {sc.run.name} on {port.config.describe()}, {args.clock}", flush=True)
    try:
        why = run(sim, port, args.clock, args.duration or sc.run.duration_s, truth, frames,
                  args.idle_timeout, lambda: bool(stopping))
    finally:
        truth.close()
        if frames is not None:
            frames.close()
        port.close()
    print(f"hil_sim: {why} after {sim.t_s:.3f} s, {sim.frames_sent} frames sent "
          f"({sim.frames_dropped} dropped by fault injection), "
          f"{sum(n.length_errors for n in sim.nodes.values())} bad commands rejected",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
