"""crane-firmware (python -m firmware): the firmware service.

Opens the bus of the configuration (or of the bus arguments), runs the 500 Hz
loop until SIGTERM or SIGINT, then stops the crane under control, disables
the drives, sends a last status frame and prints the loop statistics.
SIGUSR1 prints them at any time.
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
from drivers.dbc import PERIOD_S
from drivers.schema import positive_number
from drivers.tracelog import BlackBox

from . import config as cfgmod
from . import realtime
from .blackbox import write_meta
from .outbox import Outbox
from .safety import describe
from .service import FirmwareLoop, LoopHooks, SignalsCsv, status_line


def _unwritable(*paths: str | None) -> str | None:
    """The first output path whose directory does not exist or cannot be written, with why."""
    for path in paths:
        if path is None:
            continue
        target = Path(path)
        if target.exists() and not target.is_file():  # a directory, a FIFO nobody reads...
            return f"{path}: not a regular file"
        folder = target.resolve().parent
        if not folder.is_dir():
            return f"{path}: no directory {folder}"
        if not os.access(folder, os.W_OK):
            return f"{path}: cannot write in {folder}"
    return None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="crane-firmware", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", help=f"TOML configuration (default {cfgmod.DEFAULT_PATH})")
    add_bus_arguments(parser)
    parser.add_argument("--lockstep", action="store_true",
                        help="no sleeping: next SYNC as soon as the commands are out (tests, benches)")
    parser.add_argument("--duration", type=positive_number, help="stop after this many seconds of cycles")
    parser.add_argument("--status-line", action="store_true", help="a live one-line status on stderr")
    parser.add_argument("--signals", help="write the internal signals (every 5th cycle) to this CSV")
    parser.add_argument("--stats-json", help="write the loop statistics to this JSON file at exit")
    parser.add_argument("--quiet", action="store_true", help="no event log on stdout")
    return parser


def _open_blackbox(config: cfgmod.Config) -> BlackBox | None:
    """The black box when configured; one line and none when it cannot be opened."""
    if not config.blackbox.enabled:
        return None
    bb = config.blackbox
    try:
        blackbox = BlackBox(bb.path, bb.max_bytes, bb.keep_files)
        write_meta(bb.path, config)
        return blackbox
    except (OSError, ValueError) as exc:
        print(f"crane-firmware: black box {bb.path}: {getattr(exc, 'strerror', None) or exc}; running without it",
              file=sys.stderr)
        return None


def _say(text: str) -> None:
    """A line on stdout; once nobody reads it any more (``| head``), lines go nowhere."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        sys.stdout = open(os.devnull, "w")


def _print_stats(loop: FirmwareLoop) -> None:
    print(f"crane-firmware: {loop.stats.line()}", flush=True)


def _hooks(args, config: cfgmod.Config, log: Outbox, loop_ref: list, stopping: list) -> tuple[LoopHooks, list[Outbox]]:
    """The loop's hooks: each only queues its work for a thread (files, printing, the black box)."""
    svc = config.service
    stats_every = max(1, round(svc.stats_interval_s / PERIOD_S)) if svc.stats_interval_s else 0
    outboxes = []
    signals = None
    if args.signals:
        signals = Outbox("signals file")
        csv_file = SignalsCsv(args.signals)
        signals.on_close(csv_file.close)
        outboxes.append(signals)
    blackbox = _open_blackbox(config)
    recorder = None
    if blackbox is not None:
        box = Outbox("black box", maxsize=65536)
        box.on_close(blackbox.close)
        outboxes.append(box)
        # the time of the frame is taken here, in the loop; the writing and rotating there
        recorder = lambda msg, sent: box.put(blackbox.record, msg, time.time(), not sent)

    def on_cycle(cycle, out):
        if signals is not None and cycle % csv_file.every == 0:
            signals.put(csv_file.write, cycle, out)
        if args.status_line and cycle % 50 == 0:
            log.put(_write_status, cycle, out)
        if stats_every and cycle and cycle % stats_every == 0:
            log.put(_print_stats, loop_ref[0])

    def on_event(t_s, text):
        if not args.quiet:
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


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    problem = _unwritable(args.signals, args.stats_json)
    if problem:
        print(f"crane-firmware: {problem}", file=sys.stderr)
        return 2
    try:
        config = cfgmod.load(args.config)
    except cfgmod.ConfigError as exc:
        print(f"crane-firmware: {exc}", file=sys.stderr)
        return 2
    bus = bus_from_arguments(args, config.bus.bus_config())
    try:
        port = open_bus(bus)
    except BusUnavailable as exc:
        print(f"crane-firmware: {exc}", file=sys.stderr)
        return 2
    svc = config.service
    for problem in realtime.apply(svc.realtime_priority, svc.cpu, svc.lock_memory):
        print(f"crane-firmware: {problem}", file=sys.stderr)

    stopping: list[int] = []
    log = Outbox("log")  # every print of the running loop goes through here
    loop_ref: list[FirmwareLoop] = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    signal.signal(signal.SIGINT, lambda *_: stopping.append(1))
    # the statistics are read and printed on the log thread, never in the period
    signal.signal(signal.SIGUSR1, lambda *_: log.put(_print_stats, loop_ref[0]) if loop_ref else None)
    hooks, outboxes = _hooks(args, config, log, loop_ref, stopping)
    loop = FirmwareLoop(port, config, lockstep=args.lockstep, hooks=hooks)
    loop_ref.append(loop)
    _say(f"crane-firmware: running on {bus.describe()}{' (lockstep)' if args.lockstep else ''}, {1 / PERIOD_S:g} Hz")
    try:
        result = loop.run(args.duration)
    finally:
        port.close()
        for box in (*outboxes, log):
            box.close()
    _report(result, args, bus)
    return 0


if __name__ == "__main__":
    sys.exit(main())
