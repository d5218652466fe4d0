"""python -m hil_sim --scenario FILE [bus arguments]: the simulator process.

Emulates the drives, the gantry, cable and payload, the sensors and the
operator on the bus. With --clock lockstep it advances one 2 ms period per
SYNC received (deterministic, as fast as the bus allows); with --clock
realtime it advances on its own 500 Hz clock and answers every SYNC with the
state of the moment. The truth (every state, the operator's force, the mass)
goes to --truth as CSV, never onto the bus; --frames logs every frame sent.
"""
from __future__ import annotations

import argparse
import csv
import os
import signal
import sys
import time

from drivers.bus import BusConfig, BusUnavailable, add_bus_arguments, bus_from_arguments, open_bus
from drivers.tracelog import TraceWriter
from firmware.config import ConfigError

from . import scenario as scenario_mod
from .sim import PERIOD_S, Simulator

SYNC_ID = 0x080


class TruthWriter:
    def __init__(self, path: str | None):
        self._fh = open(path, "w", newline="") if path else None
        self._writer = None

    def write(self, row: dict) -> None:
        if self._fh is None:
            return
        if self._writer is None:
            self._writer = csv.DictWriter(self._fh, fieldnames=list(row))
            self._writer.writeheader()
        self._writer.writerow(row)

    def close(self) -> None:
        if self._fh:
            self._fh.close()


def run(sim: Simulator, port, clock: str, duration_s: float, truth: TruthWriter,
        frames: TraceWriter | None, idle_timeout_s: float, stop) -> str:
    """The bus loop; returns why it ended."""
    crash_at = min((f.start_s for f in sim.sc.faults if f.kind == "sim_crash"), default=None)
    if crash_at is not None:
        inner_stop = stop

        def stop():
            if sim.t_s >= crash_at:
                truth.close()  # what happened until now is on disk, then a hard death
                if frames is not None:
                    frames.close()
                os.kill(os.getpid(), signal.SIGKILL)
            return inner_stop()
    def send(msgs):
        for msg in msgs:
            port.send(msg)
            if frames is not None:
                frames.write(msg, time.time())

    def received(msg):
        sim.on_frame(msg)
        if frames is not None:  # the firmware's commands and status, for the record
            frames.write(msg, time.time())

    if clock == "lockstep":
        last = time.monotonic()
        started = False  # the bus master may take a while to come up: wait longer for it
        while not stop():
            msg = port.recv(0.2)
            if msg is None:
                if time.monotonic() - last > (idle_timeout_s if started else max(idle_timeout_s, 60.0)):
                    return f"no SYNC for {idle_timeout_s:g} s" if started else "no bus master (no SYNC)"
                continue
            last = time.monotonic()
            started = True
            if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
                send(sim.period())
                truth.write(sim.truth())
                if sim.t_s >= duration_s:
                    return "duration reached"
            else:
                received(msg)
        return "stopped"
    # real time: the clock starts with the bus master's first SYNC, so the scenario's
    # timeline is the firmware's; every node samples on SYNC and answers at once
    while not stop():
        msg = port.recv(0.2)
        if msg is None:
            continue
        if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            send(sim.answer_sync())
            break
        received(msg)
    else:
        return "stopped"
    deadline = time.monotonic() + PERIOD_S
    while not stop():
        now = time.monotonic()
        if now >= deadline:
            sim.advance()
            truth.write(sim.truth())
            deadline += PERIOD_S
            if now - deadline > 0.1:  # far behind (suspended): do not try to catch up
                deadline = now + PERIOD_S
            if sim.t_s >= duration_s:
                return "duration reached"
            continue
        msg = port.recv(deadline - now)
        if msg is None:
            continue
        if msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            send(sim.answer_sync())
        else:
            received(msg)
    return "stopped"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hil_sim", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", required=True,
                        help="scenario TOML file, or the name of a shipped one: "
                             + ", ".join(p.stem for p in scenario_mod.shipped()))
    add_bus_arguments(parser)
    parser.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    parser.add_argument("--truth", help="write the true state of every period to this CSV")
    parser.add_argument("--frames", help="log every frame sent and every one received but SYNC "
                                         "(suffix picks the format)")
    parser.add_argument("--idle-timeout", type=float, default=10.0,
                        help="lockstep: give up after this long without a SYNC (default 10 s)")
    args = parser.parse_args(argv)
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
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stopping.append(True))
    sim = Simulator(sc)
    truth = TruthWriter(args.truth)
    frames = TraceWriter(args.frames) if args.frames else None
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
          f"{sum(m.health.errors() for m in sim.receiver.monitors.values())} bad commands rejected",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
