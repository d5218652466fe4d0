"""crane-replay (python -m firmware.replay): CAN traces after the fact.

    crane-replay offline TRACE [--config FILE] [--out-trace F] [--signals F.csv] [--tolerance V]
    crane-replay play TRACE [bus arguments] [--speed F] [--gap S] [--skip S] [--ids ..] [--loop N]
    crane-replay inspect TRACE [--decode] [--bitrate BPS]

offline feeds the trace's sensor, drive and pendant frames, SYNC by SYNC,
through the firmware's own ``step`` (no bus, no sleeping), writes the commands
it computes and the per-cycle internal signals, and compares its commands with
those recorded: the first diverging cycle and the largest difference per
signal; exit status 1 past the tolerance. Every format python-can reads
(candump .log, .asc, .blf, .trc, .csv, and .gz of them), chosen by suffix.
Bad input (a file, a number, a meta file beside the trace) is one line and exit
status 2.
"""
from __future__ import annotations

import argparse
import csv
import gc
import json
import math
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import can

from drivers.bus import BusUnavailable, add_bus_arguments, bus_from_arguments, open_bus
from drivers.busload import frame_bits_worst
from drivers.canopen_plan import DRIVE_NODES, NMT_START
from drivers.cli import ArgumentParser, bitrate, int_in, non_negative_number, output_file, output_trace, positive_number
from drivers.codec import Codec, FrameError, Packer
from drivers.dbc import PERIOD_S
from drivers.e2e import counter_delta
from drivers.frames import DRIVE_COMMANDS, FirmwareMode, Sync
from drivers.tracelog import TraceError, TraceWriter, read_trace

from . import config as cfgmod
from .blackbox import meta_path, recorded_config
from .cycle import initial_state, step
from .inputs import inputs_from_receiver
from .inputs import receiver as make_receiver
from .outputs import drive_pdos
from .safety import describe

FIRMWARE_OUTPUTS = ("DRIVE_X_CMD", "DRIVE_Y_CMD", "DRIVE_Z_CMD", "FW_STATUS", "FW_LOOP_STATS", "HB_FIRMWARE", "NMT")
COMPARED = ("x_mps", "y_mps", "z_mps", "x_word", "y_word", "z_word")


@dataclass
class Cycle:
    t_sync: float
    inputs: list = field(default_factory=list)
    recorded: dict = field(default_factory=dict)  # axis -> DrivePdoCommand (its RPDO1, counts/s)
    status_sent: bool = False
    #: frames that came after the last cycle's commands, before this SYNC: the
    #: windowed loop drained them as late (checked, counted, not used)
    late: list = field(default_factory=list)
    #: periods elapsed since the last SYNC (from the SYNC counter)
    periods: int = 1
    #: drives the firmware's background master sent an NMT start in this period (it
    #: configured them again, after a reset mid-run): the cycle's input the service gave it
    configured: frozenset = frozenset()


#: a counter step beyond this many periods (240 ms, half the counter's range) is taken as
#: a counter gone wrong (backwards, corrupt), not a pause: one period, and reported
MAX_SYNC_STEP = 120


def _sync_periods(msg: can.Message, previous: int | None, anomalies: dict) -> tuple[int, int | None]:
    """(periods since the last SYNC, this SYNC's counter): a SYNC without its counter
    byte (recordings before the windowed loop) counts one period; a counter outside
    1..240, repeated, or stepping implausibly far counts one and is reported."""
    if len(msg.data) < 1:
        return 1, None
    counter = msg.data[0]
    if not 1 <= counter <= 240:
        anomalies["invalid"] = anomalies.get("invalid", 0) + 1
        return 1, previous
    if previous is None:
        return 1, counter
    step = (counter - previous) % 240
    if step == 0:
        anomalies["repeated"] = anomalies.get("repeated", 0) + 1
        return 1, counter
    if step > MAX_SYNC_STEP:
        anomalies["implausible step"] = anomalies.get("implausible step", 0) + 1
        return 1, counter
    return step, counter


def split_cycles(frames: list[can.Message], codec: Codec) -> tuple[list[Cycle], dict, dict]:
    """The trace SYNC by SYNC (its cycles, unknown identifiers, SYNC counter anomalies).
    A frame that came after the firmware's commands of a
    cycle waited in the live loop's queue until the next SYNC: a loop with SYNC windows
    (its SYNCs carry a counter) drained it as late, an earlier loop used it in its next
    collection. Either way it goes to the next cycle, as late or as input."""
    sync_id = codec.specs["SYNC"].frame_id
    cmd_ids = {codec.specs[n].frame_id: n[6] for n in DRIVE_COMMANDS}
    output_ids = {codec.specs[n].frame_id for n in FIRMWARE_OUTPUTS}
    status_id = codec.specs["FW_STATUS"].frame_id
    nmt_id = codec.specs["NMT"].frame_id
    axis_of_node = {node: axis for axis, node in DRIVE_NODES.items()}
    cycles: list[Cycle] = []
    cur: Cycle | None = None
    late: list = []
    counter = None
    sync_anomalies: dict[str, int] = {}
    unknown: dict[int, int] = defaultdict(int)
    for msg in frames:
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        if msg.arbitration_id == sync_id and not msg.is_extended_id:
            if cur is not None:
                cycles.append(cur)
            periods, counter = _sync_periods(msg, counter, sync_anomalies)
            cur = Cycle(msg.timestamp, [], {}, periods=periods)
            if counter is None:
                cur.inputs = late
            else:
                cur.late = late
            late = []
            continue
        if msg.arbitration_id not in codec.by_id or msg.is_extended_id:
            unknown[msg.arbitration_id] += 1
        if cur is None:
            continue  # before the first SYNC: no cycle to belong to
        axis = cmd_ids.get(msg.arbitration_id)
        if axis is not None:
            try:
                cur.recorded[axis] = codec.decode(codec.specs[f"DRIVE_{axis}_CMD"], msg.data)[0]
            except FrameError:
                pass
        elif msg.arbitration_id in output_ids:
            cur.status_sent |= msg.arbitration_id == status_id
            if msg.arbitration_id == nmt_id and len(msg.data) >= 2 and msg.data[0] == NMT_START \
                    and msg.data[1] in axis_of_node:
                cur.configured |= {axis_of_node[msg.data[1]]}
        elif cur.recorded:
            late.append(msg)
        else:
            cur.inputs.append(msg)
    if cur is not None and cur.recorded:
        cycles.append(cur)
    return cycles, dict(unknown), sync_anomalies


@dataclass
class Comparison:
    cycles: int = 0
    compared: int = 0
    first_divergence: dict = field(default_factory=dict)  # signal -> cycle
    max_diff: dict = field(default_factory=lambda: {k: 0.0 for k in COMPARED})

    def add(self, k: int, wire: list, recorded: dict, tolerance: float, drives) -> None:
        """One cycle: our RPDO1s per axis against the recorded ones, velocities in m/s
        (``drives``: the [drives] section, the counts per metre)."""
        self.cycles += 1
        if len(recorded) != 3:
            return
        self.compared += 1
        for axis, ours in zip("XYZ", wire):
            theirs = recorded[axis]
            a = axis.lower()
            cpm = drives.counts_per_m(axis)
            word = ours.control_word
            for sig, d in ((f"{a}_mps", abs(ours.target_velocity - theirs.target_velocity) / cpm),
                           (f"{a}_word", float(word != theirs.control_word))):
                self.max_diff[sig] = max(self.max_diff[sig], d)
                if d > tolerance and sig not in self.first_divergence:
                    self.first_divergence[sig] = k

    def diverged(self, tolerance: float) -> bool:
        return any(v > tolerance for v in self.max_diff.values())


def offline(trace: str, config: cfgmod.Config, out_trace: str | None, signals_csv: str | None,
            tolerance: float, report=print) -> tuple[Comparison, dict]:
    codec = Codec()
    # the trace's hundreds of thousands of frames live for the whole replay: keep the
    # garbage collector from walking them again and again (nothing here makes cycles)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        frames = read_trace(trace)
        cycles, unknown, sync_anomalies = split_cycles(frames, codec)
    except BaseException:
        if gc_was:
            gc.enable()
        raise
    if not cycles:
        raise TraceError(f"{trace}: no SYNC in it: not a trace of this crane's bus")
    _report_configuration(trace, config, report)
    if sync_anomalies:
        report("replay: SYNC counter anomalies, each taken as one period: "
               + ", ".join(f"{n} {kind}" for kind, n in sync_anomalies.items()))
    if unknown:
        report("replay: unknown identifiers (ignored): " +
               ", ".join(f"0x{i:03X} x{n}" for i, n in sorted(unknown.items())))
    # the service sends FW_STATUS every cycle once it is shutting down (else on its
    # schedule): a status off schedule marks the cycles of the shutdown
    status_schedule = codec.specs["FW_STATUS"].schedule
    shutdown_from = next((k for k, c in enumerate(cycles) if c.status_sent and not status_schedule.due(k)),
                         None)
    rx = make_receiver(codec, config)
    state = initial_state(config)
    packer = Packer(codec)
    writer = TraceWriter(out_trace) if out_trace else None
    sig_fh = open(signals_csv, "w", newline="") if signals_csv else None
    sig_writer = None
    cmp = Comparison()
    try:
        for k, cyc in enumerate(cycles):
            for msg in cyc.late:
                rx.feed(msg, late=True)
            for msg in cyc.inputs:
                rx.feed(msg)
            # (the service hands the worker's report to the period after it: the NMT start
            # of the period before)
            configured = cycles[k - 1].configured if k else frozenset()
            inputs = inputs_from_receiver(rx, k, shutdown=shutdown_from is not None and k >= shutdown_from,
                                          periods=cyc.periods, configured=(configured, frozenset()))
            rx.tick()
            state, out = step(state, inputs, config)
            # as on the wire (the drives' counts per second), so they compare exactly
            wire = drive_pdos(out.commands, config.drives)
            if writer is not None:
                writer.write(packer.pack("SYNC", Sync(k % 240 + 1)), cyc.t_sync)
                for name, c in zip(DRIVE_COMMANDS, wire):
                    writer.write(packer.pack(name, c), cyc.t_sync)
            if sig_fh is not None:
                if sig_writer is None:
                    sig_writer = csv.writer(sig_fh)
                    sig_writer.writerow(["cycle", "t_s", *out.signals, "mode_name", "fault_names"])
                sig_writer.writerow([k, f"{cyc.t_sync - cycles[0].t_sync:.6f}",
                                     *(f"{v:.9g}" for v in out.signals.values()),
                                     FirmwareMode(out.status.mode).name, describe(out.status.fault_bits)])
            cmp.add(k, wire, cyc.recorded, tolerance, config.drives)
    finally:
        if gc_was:
            gc.enable()
        if writer is not None:
            writer.close()
        if sig_fh is not None:
            sig_fh.close()
    return cmp, unknown


def _report_configuration(trace: str, config: cfgmod.Config, report) -> None:
    """Say when the trace was recorded with another configuration than this one."""
    recorded, recorded_fp = recorded_config(trace)
    if recorded is None:
        report(f"replay: no {meta_path(trace).name} beside the trace: cannot tell which configuration "
               "recorded it")
    elif recorded_fp != cfgmod.fingerprint(config):
        diffs = _config_diff(recorded, cfgmod.as_dict(config))
        report(f"replay: the trace was recorded with another configuration "
               f"({recorded_fp} there, {cfgmod.fingerprint(config)} here): "
               + ("; ".join(diffs[:8]) or "unknown differences"))


def _config_diff(recorded: dict, given: dict, prefix: str = "") -> list[str]:
    """``section.key recorded -> given`` for every behaviour key that differs."""
    out = []
    for key, v in given.items():
        if not prefix and key in cfgmod.NOT_BEHAVIOUR:
            continue
        r = recorded.get(key, "?") if isinstance(recorded, dict) else "?"
        if isinstance(v, dict):
            out.extend(_config_diff(r if isinstance(r, dict) else {}, v, f"{prefix}{key}."))
        elif str(r) != str(v):
            out.append(f"{prefix}{key} {r} -> {v}")
    if isinstance(recorded, dict):  # what the recording had and this layout has not
        out.extend(f"{prefix}{key} {r} -> (none)" for key, r in recorded.items()
                   if key not in given and not (not prefix and key in cfgmod.NOT_BEHAVIOUR))
    return out


def inspect(trace: str, decode: bool, bitrate: int = 1_000_000, out=print) -> dict:
    codec = Codec()
    frames = read_trace(trace)
    per_id: dict[int, list[float]] = defaultdict(list)
    counters: dict[int, int] = {}
    jumps = defaultdict(int)
    repeats = defaultdict(int)
    bad = defaultdict(int)
    bits = 0
    for msg in frames:
        per_id[msg.arbitration_id].append(msg.timestamp)
        bits += frame_bits_worst(len(msg.data))
        spec = None if msg.is_extended_id else codec.by_id.get(msg.arbitration_id)
        if spec is None:
            if decode:
                out(f"{msg.timestamp:.6f} 0x{msg.arbitration_id:03X} unknown {msg.data.hex()}")
            continue
        try:
            frame, counter = codec.decode(spec, msg.data)
        except FrameError as exc:
            bad[(msg.arbitration_id, exc.kind)] += 1
            if decode:
                out(f"{msg.timestamp:.6f} {spec.name} BAD {exc.kind}: {msg.data.hex()}")
            continue
        if counter is not None:
            prev = counters.get(msg.arbitration_id)
            if prev is not None:
                d = counter_delta(prev, counter)
                if d == 0:
                    repeats[msg.arbitration_id] += 1
                elif d > 1:
                    jumps[msg.arbitration_id] += 1
            counters[msg.arbitration_id] = counter
        if decode:
            out(f"{msg.timestamp:.6f} {spec.name} {frame}")
    t0, t1 = frames[0].timestamp, frames[-1].timestamp
    duration = max(t1 - t0, 0.0)
    rows = []
    out(f"{trace}: {len(frames)} frames over {duration:.3f} s")
    out(f"{'id':>5} {'frame':16} {'count':>7} {'rate Hz':>8} {'gap min/mean/max ms':>22} {'jumps':>6} {'repeats':>7} {'bad':>5}")
    for fid in sorted(per_id):
        ts = per_id[fid]
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        name = codec.by_id[fid].name if fid in codec.by_id else "UNKNOWN"
        nbad = sum(n for (i, _), n in bad.items() if i == fid)
        row = {"id": fid, "name": name, "count": len(ts),
               "rate_hz": (len(ts) - 1) / duration if len(ts) > 1 and duration > 0 else 0.0,
               "gap_min_ms": min(gaps) * 1e3 if gaps else 0.0, "gap_mean_ms": sum(gaps) / len(gaps) * 1e3 if gaps else 0.0,
               "gap_max_ms": max(gaps) * 1e3 if gaps else 0.0, "counter_jumps": jumps[fid], "repeats": repeats[fid],
               "bad": nbad}
        rows.append(row)
        out(f"0x{fid:03X} {name:16} {row['count']:7d} {row['rate_hz']:8.1f} "
            f"{row['gap_min_ms']:7.2f}/{row['gap_mean_ms']:6.2f}/{row['gap_max_ms']:7.2f} "
            f"{row['counter_jumps']:6d} {row['repeats']:7d} {nbad:5d}")
    crc = sum(n for (_, kind), n in bad.items() if kind == "crc")
    unknown = {r["id"]: r["count"] for r in rows if r["name"] == "UNKNOWN"}
    load, load_text = bus_load(bits, duration, bitrate)
    out(f"CRC errors {crc}, other bad frames {sum(bad.values()) - crc}, counter jumps {sum(jumps.values())}, "
        f"repeats {sum(repeats.values())}")
    out("unknown identifiers: " + (", ".join(f"0x{i:03X} x{n}" for i, n in unknown.items()) or "none"))
    out(f"bus load: {load_text}")
    return {"frames": len(frames), "duration_s": duration, "ids": rows, "crc_errors": crc,
            "unknown": unknown, "bus_load_pct": load}


def bus_load(bits: int, span_s: float, bitrate_bps: int) -> tuple[float | None, str]:
    """(load in %, as printed) of ``bits`` over the whole SYNC periods a trace spans (a
    trace of n cycles, first SYNC to last command, spans n - 1 periods and a part of
    one). None when there is no such figure: a trace shorter than one period, or
    timestamps that put more on the bus than it carries (not a live recording's)."""
    if not span_s >= PERIOD_S:  # (nan too)
        return None, f"n/a (trace shorter than one SYNC period, {PERIOD_S * 1e3:g} ms)"
    window_s = math.ceil(span_s / PERIOD_S - 1e-6) * PERIOD_S
    load = 100 * bits / (window_s * bitrate_bps)
    if load > 100:
        return None, (f"n/a ({bits} bits in {window_s * 1e3:g} ms: more than a {bitrate_bps / 1e6:g} Mbit/s bus "
                      "carries; the timestamps are not a live recording's)")
    return load, f"{load:.1f} % over {window_s:g} s (worst-case stuffing at {bitrate_bps / 1e6:g} Mbit/s)"


def play(trace: str, port, speed: float, gap_s: float, skip_s: float | None, ids: set[int] | None,
         exclude: set[int], loops: int) -> dict:
    """Put a trace on a live bus with its timing; returns the send-time errors."""
    frames = [m for m in read_trace(trace)
              if (ids is None or m.arbitration_id in ids) and m.arbitration_id not in exclude]
    errors_us = []
    sent = 0
    for _ in range(max(1, loops)):
        schedule, t = [], 0.0
        for prev, msg in zip([None] + frames[:-1], frames):
            if prev is not None:
                d = (msg.timestamp - prev.timestamp) / speed
                if skip_s is not None and d > skip_s:
                    d = gap_s
                t += max(d, gap_s)
            schedule.append(t)
        start = time.monotonic() + 0.01
        for when, msg in zip(schedule, frames):
            target = start + when
            now = time.monotonic()
            if target - now > 0.0003:
                time.sleep(target - now - 0.0002)
            while time.monotonic() < target:
                pass
            port.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                  is_extended_id=msg.is_extended_id, check=False))
            errors_us.append((time.monotonic() - target) * 1e6)
            sent += 1
    errors_us.sort()
    p99 = errors_us[min(len(errors_us) - 1, int(0.99 * len(errors_us)))] if errors_us else 0.0
    return {"sent": sent, "timing_p50_us": errors_us[len(errors_us) // 2] if errors_us else 0.0,
            "timing_p99_us": p99, "timing_max_us": errors_us[-1] if errors_us else 0.0}


#: the largest identifier there is (29 bits, extended); standard ones end at 0x7FF
MAX_ID = 0x1FFFFFFF


def _ids(text: str) -> set[int]:
    """Identifiers in hex, comma separated (``180,181``, ``0x1A0``)."""
    try:
        ids = {int(x, 16) for x in text.split(",") if x.strip()}
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be identifiers in hex, comma separated (180,181)") from None
    if not ids or not all(0 <= i <= MAX_ID for i in ids):
        raise argparse.ArgumentTypeError(f"{text!r}: must be identifiers in hex, 0 to {MAX_ID:X}, comma separated")
    return ids


def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="crane-replay", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("offline", help="run a trace through the firmware's cycle and compare")
    p.add_argument("trace")
    p.add_argument("--config", help="firmware configuration (default: the shipped one)")
    p.add_argument("--out-trace", type=output_trace, help="write the commands computed here as a trace "
                                                          "(.log .asc .blf .trc .csv, .gz but for .blf)")
    p.add_argument("--signals", type=output_file, help="write the per-cycle internal signals as CSV")
    p.add_argument("--tolerance", type=non_negative_number, default=1e-4,
                   help="largest command difference accepted, m/s, finite, 0 or more (default 1e-4, one LSB)")
    p.add_argument("--json", type=output_file, help="write the comparison as JSON")
    p = sub.add_parser("play", help="put a trace on a live bus with its timing")
    p.add_argument("trace")
    add_bus_arguments(p)
    p.add_argument("--speed", type=positive_number, default=1.0, help="speed factor, above 0 (2: twice as fast)")
    p.add_argument("--gap", type=non_negative_number, default=0.0, help="minimum gap between frames, s")
    p.add_argument("--skip", type=non_negative_number, help="gaps longer than this (s) shrink to --gap")
    p.add_argument("--ids", type=_ids, help="only these identifiers (hex, comma separated)")
    p.add_argument("--exclude-ids", type=_ids, help="never these identifiers (hex, comma separated)")
    p.add_argument("--loop", type=int_in(1, 1_000_000), default=1, help="play it this many times")
    p.add_argument("--json", type=output_file, help="write the send-timing statistics as JSON")
    p = sub.add_parser("inspect", help="decode and summarise a trace")
    p.add_argument("trace")
    p.add_argument("--decode", action="store_true", help="print every decoded frame")
    p.add_argument("--bitrate", type=bitrate, default=1_000_000,
                   help="bit/s of the bus, for its load: 10000 to 1000000 (default 1000000)")
    return parser


def _play(args) -> int:
    try:
        cfg = cfgmod.load(None)
        port = open_bus(bus_from_arguments(args, cfg.bus.bus_config()))
    except BusUnavailable as exc:
        print(f"crane-replay: {exc}", file=sys.stderr)
        return 2
    with port:
        res = play(args.trace, port, args.speed, args.gap, args.skip, args.ids,
                   args.exclude_ids or set(), args.loop)
    print(f"crane-replay: sent {res['sent']} frames, timing error p50 {res['timing_p50_us']:.0f} us, "
          f"p99 {res['timing_p99_us']:.0f} us")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


def _offline(args) -> int:
    config = cfgmod.load(args.config)
    t0 = time.perf_counter()
    cmp, _ = offline(args.trace, config, args.out_trace, args.signals, args.tolerance)
    elapsed = time.perf_counter() - t0
    print(f"replay: {cmp.cycles} cycles in {elapsed:.2f} s ({cmp.cycles / max(elapsed, 1e-9):.0f} cycles/s, "
          f"{cmp.cycles * PERIOD_S / max(elapsed, 1e-9):.1f} x real time), {cmp.compared} compared")
    for sig in COMPARED:
        first = cmp.first_divergence.get(sig)
        print(f"  {sig:7} largest difference {cmp.max_diff[sig]:.6g}"
              + (f", first diverging cycle {first}" if first is not None else ""))
    if args.json:
        Path(args.json).write_text(json.dumps({"cycles": cmp.cycles, "compared": cmp.compared,
                                               "max_diff": cmp.max_diff, "first_divergence": cmp.first_divergence,
                                               "seconds": elapsed}, indent=2))
    if cmp.compared == 0:
        print("replay: no recorded commands in the trace to compare with", file=sys.stderr)
        return 1
    if cmp.diverged(args.tolerance):
        first = min(cmp.first_divergence.values())
        print(f"replay: DIVERGES from cycle {first} (tolerance {args.tolerance:g})")
        return 1
    print("replay: matches the recording")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "inspect":
            inspect(args.trace, args.decode, args.bitrate)
            return 0
        return _play(args) if args.cmd == "play" else _offline(args)
    except (TraceError, cfgmod.ConfigError) as exc:
        print(f"crane-replay: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output file that cannot be written
        print(f"crane-replay: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
