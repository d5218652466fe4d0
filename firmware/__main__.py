"""crane-firmware (python -m firmware): the firmware service.

Opens the bus of the configuration (or of the bus arguments), runs the 500 Hz
loop until SIGTERM or SIGINT, then stops the crane under control, disables
the drives, sends a last status frame and prints the loop statistics.
SIGUSR1 prints them at any time. Mode changes, faults and resets are always
printed; --quiet leaves out only the periodic statistics.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from drivers.bus import BusUnavailable, add_bus_arguments, bus_from_arguments, open_bus
from drivers.canopen_master import StartupError
from drivers.cli import ArgumentParser, output_file, positive_number
from drivers.dbc import PERIOD_S
from drivers.tracelog import BlackBox

from . import config as cfgmod
from . import realtime
from .blackbox import write_meta
from .drive_startup import DriveRecovery, PortSender, start_drives
from .outbox import Outbox
from .safety import describe
from .service import FirmwareLoop, LoopHooks, SignalsCsv, status_line

#: how soon another thread must hand the GIL to the loop (see main)
GIL_SWITCH_INTERVAL_S = 1e-4

def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="crane-firmware", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", help=f"TOML configuration (default {cfgmod.DEFAULT_PATH})")
    add_bus_arguments(parser)
    parser.add_argument("--lockstep", action="store_true",
                        help="no sleeping: next SYNC as soon as the commands are out (tests, benches)")
    parser.add_argument("--duration", type=positive_number, help="stop after this many seconds (periods elapsed, missed included)")
    parser.add_argument("--status-line", action="store_true", help="a live one-line status on stderr")
    parser.add_argument("--signals", type=output_file, help="write the internal signals (every 5th cycle) to this CSV")
    parser.add_argument("--stats-json", type=output_file, help="write the loop statistics to this JSON file at exit")
    parser.add_argument("--quiet", action="store_true",
                        help="no periodic statistics ([service] stats_interval_s); mode changes, faults and "
                             "resets are printed all the same")
    return parser


def _watchdog_problem(config: cfgmod.Config) -> str | None:
    """Under a systemd watchdog (WatchdogSec, passed as WATCHDOG_USEC): a keep-alive
    slower than half of it would have the service killed in the middle of its work."""
    usec, pid = os.environ.get("WATCHDOG_USEC"), os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid != str(os.getpid())):
        return None
    try:
        limit_s = int(usec) / 1e6
    except ValueError:
        return None
    interval = config.service.watchdog_interval_s
    if interval <= limit_s / 2:
        return None
    return (f"service.watchdog_interval_s = {interval:g}: the unit's WatchdogSec is {limit_s:g} s; the keep-alive "
            f"must come at least every half of it (lower the interval or raise WatchdogSec)")


def _open_blackbox(config: cfgmod.Config, source: str) -> BlackBox | None:
    """The black box when configured; raises ConfigError when it cannot be opened
    (at the start: a black box configured and not recording is a bad configuration)."""
    if not config.blackbox.enabled:
        return None
    bb = config.blackbox
    target = Path(bb.path)
    if target.exists() and not target.is_file():  # a directory, a FIFO nobody reads...
        raise cfgmod.ConfigError([f"blackbox.path = {bb.path!r}: not a regular file"], source)
    try:
        blackbox = BlackBox(bb.path, bb.max_bytes, bb.keep_files)
        write_meta(bb.path, config)
        return blackbox
    except (OSError, ValueError) as exc:
        raise cfgmod.ConfigError([f"blackbox.path = {bb.path!r}: cannot record there: "
                                  f"{getattr(exc, 'strerror', None) or exc}"], source) from None


def _say(text: str) -> None:
    """A line on stdout; once nobody reads it any more (``| head``), lines go nowhere."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        sys.stdout = open(os.devnull, "w")


def _print_stats(loop: FirmwareLoop) -> None:
    print(f"crane-firmware: {loop.stats.line()}", flush=True)


def _hooks(args, config: cfgmod.Config, blackbox: BlackBox | None, log: Outbox, loop_ref: list,
           stopping: list) -> tuple[LoopHooks, list[Outbox]]:
    """The loop's hooks: each only queues its work for a thread (files, printing, the black box)."""
    svc = config.service
    stats_every = max(1, round(svc.stats_interval_s / PERIOD_S)) if svc.stats_interval_s and not args.quiet else 0
    outboxes = []
    signals = None
    if args.signals:
        signals = Outbox("signals file")
        csv_file = SignalsCsv(args.signals)
        signals.on_close(csv_file.close)
        outboxes.append(signals)
    recorder = None
    pending: list = []  # this period's frames for the black box
    if blackbox is not None:
        box = Outbox("black box", maxsize=4096)
        box.on_close(blackbox.close)
        outboxes.append(box)
        # the time of the frame is taken here, in the loop; the frames of a period go to
        # the writer's thread at once (one queue operation, one wake-up of the thread a
        # period, not one a frame), the writing and rotating there
        recorder = lambda msg, sent: pending.append((msg, time.time(), not sent))

    def on_cycle(cycle, out):
        if pending:
            box.put(blackbox.record_many, pending.copy())
            pending.clear()
        if signals is not None and cycle % csv_file.every == 0:
            signals.put(csv_file.write, cycle, out)
        if args.status_line and cycle % 50 == 0:
            log.put(_write_status, cycle, out)
        if stats_every and cycle and cycle % stats_every == 0:
            log.put(_print_stats, loop_ref[0])

    def on_event(t_s, text):  # mode changes, faults, resets: always, the journal keeps them
        log.put(print, f"crane-firmware: t {t_s:.3f} s: {text}")

    hooks = LoopHooks(on_cycle=on_cycle, on_event=on_event, should_stop=lambda: bool(stopping), recorder=recorder)
    return hooks, outboxes


def _write_status(cycle, out) -> None:
    sys.stderr.write(status_line(cycle, out))
    sys.stderr.flush()


def _report(result, args, bus) -> None:
    """The end of a run: the statistics file first, then why, the faults, the loop
    statistics and the receive errors on stdout (which may be a closed pipe by now)."""
    if args.stats_json:
        try:
            with open(args.stats_json, "w") as fh:
                json.dump({**result.stats.summary(), "bus": bus.describe(), "reason": result.reason,
                           "faults": result.final_faults, "receive_errors": result.receive_errors}, fh, indent=2)
        except OSError as exc:
            print(f"crane-firmware: cannot write {args.stats_json}: {exc.strerror}", file=sys.stderr)
    _print_report(result, args)


def _print_report(result, args) -> None:
    if args.status_line:
        sys.stderr.write("\n")
    _say(f"crane-firmware: {result.reason}; faults: {describe(result.final_faults)}")
    _say(f"crane-firmware: {result.stats.line()}")
    if result.receive_errors:
        _say("crane-firmware: receive errors: " + "; ".join(
            f"{n} " + ", ".join(f"{k} {v}" for k, v in e.items()) for n, e in result.receive_errors.items()))


def _start(args):
    """(configuration, black box, bus, port): everything that can be wrong with the
    input, found before the loop starts; raises ConfigError or BusUnavailable."""
    source = args.config or str(cfgmod.DEFAULT_PATH)
    config = cfgmod.load(args.config)
    problem = _watchdog_problem(config)
    if problem:
        raise cfgmod.ConfigError([problem], source)
    blackbox = _open_blackbox(config, source)
    bus = bus_from_arguments(args, config.bus.bus_config())
    try:
        return config, blackbox, bus, open_bus(bus)
    except BusUnavailable:
        if blackbox is not None:
            blackbox.close()
        raise


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        config, blackbox, bus, port = _start(args)
    except (cfgmod.ConfigError, BusUnavailable) as exc:
        print(f"crane-firmware: {exc}", file=sys.stderr)
        return 2
    svc = config.service
    for problem in realtime.apply(svc.realtime_priority, svc.cpu, svc.lock_memory):
        print(f"crane-firmware: {problem}", file=sys.stderr)
    identities = {}
    if config.drives.startup:
        # the drives' NMT master, before the loop (SDO and NMT never run in the period)
        try:
            identities = start_drives(port, config, _say)
        except StartupError as exc:
            print(f"crane-firmware: drive start-up failed: {exc}", file=sys.stderr)
            port.close()
            if blackbox is not None:
                blackbox.close()
            return 3

    # the outboxes' threads (log, signals, black box) share the GIL with the loop: at
    # Python's default 5 ms switch interval a writer holding it can delay a period past
    # its deadline; at 100 us it hands the GIL over within a fraction of the period
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    stopping: list[int] = []
    log = Outbox("log")  # every print of the running loop goes through here
    loop_ref: list[FirmwareLoop] = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    signal.signal(signal.SIGINT, lambda *_: stopping.append(1))
    # the statistics are read and printed on the log thread, never in the period
    signal.signal(signal.SIGUSR1, lambda *_: log.put(_print_stats, loop_ref[0]) if loop_ref else None)
    hooks, outboxes = _hooks(args, config, blackbox, log, loop_ref, stopping)
    # a drive that resets mid-run is configured again on the operator's reset, by a thread
    recovery = (DriveRecovery(PortSender(port, hooks.recorder), config, identities=identities)
                if config.drives.startup else None)
    loop = FirmwareLoop(port, config, lockstep=args.lockstep, hooks=hooks, recovery=recovery)
    loop_ref.append(loop)
    _say(f"crane-firmware: running on {bus.describe()}{' (lockstep)' if args.lockstep else ''}, {1 / PERIOD_S:g} Hz")
    try:
        result = loop.run(args.duration)
    finally:
        if recovery is not None:
            recovery.close()
        port.close()
        for box in (*outboxes, log):
            box.close()
    _report(result, args, bus)
    return 0


if __name__ == "__main__":
    sys.exit(main())
