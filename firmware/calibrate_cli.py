"""crane-calibrate: commissioning of the Hall sensors, written into the site configuration.

    crane-calibrate --config /etc/crane-assist/firmware.toml --cable-length-m 1.234

The firmware must not run (systemctl stop crane-firmware@can0) and the drives
stay disabled: this tool sends no command. The sensor nodes only answer a
SYNC, so it sends SYNC (the DBC's 500 Hz, with its counter) itself, and
listens to CABLE_ANGLE and WINCH_SENSOR. Another node sending SYNC or a drive
command (the firmware running) stops it.

1. still (--still-s): the payload hangs still; measure the cable with a tape,
   pivot to attachment, and give it as --cable-length-m (without it the Hall
   length offset is left as it is). The phase starts again if the payload moves.
2. swing (--swing-s): swing the payload by hand, a few degrees (at least 2) in
   x and in y.

It prints what it measured and writes [angle_sensor.x], [angle_sensor.y]
hall_offset_rad and hall_gain and [winch] hall_offset_m into the file, keeping
the rest of it and its comments; the file written must load. A measurement it
refuses (too little swing, a gain out of range, a bad fit) writes nothing and
exits 1; --dry-run prints the result and writes nothing.
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import tempfile
import time
from pathlib import Path

import tomlkit
from tomlkit.items import InlineTable

from drivers.bus import BusUnavailable, add_bus_arguments, bus_from_arguments, open_bus
from drivers.cli import ArgumentParser, positive_number, unwritable
from drivers.codec import Codec, Packer
from drivers.dbc import PERIOD_S
from drivers.frames import Sync

from . import config as cfgmod
from .calibrate import CalibrationResult, CalibrationSettings, Calibrator
from .inputs import receiver as make_receiver

PROG = "crane-calibrate"
#: a sensor node silent this long is no node
SILENT_S = 1.0


def _parser() -> ArgumentParser:
    d = CalibrationSettings()
    parser = ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", required=True, help="the site's TOML configuration: read, and written")
    add_bus_arguments(parser)
    parser.add_argument("--cable-length-m", type=positive_number,
                        help="the tape: pivot to attachment, measured while the payload hangs still")
    parser.add_argument("--still-s", type=positive_number, default=d.still_s, help=f"still phase (default {d.still_s:g})")
    parser.add_argument("--swing-s", type=positive_number, default=d.swing_s, help=f"swing phase (default {d.swing_s:g})")
    parser.add_argument("--timeout", type=positive_number, default=120.0,
                        help="give up when the phases have not ended after this many seconds (default 120)")
    parser.add_argument("--dry-run", action="store_true", help="print the result, write nothing")
    parser.add_argument("--lockstep", action="store_true",
                        help="the next SYNC as soon as the sensor frames of the last are in (a simulator "
                             "in lockstep: tests)")
    return parser


def _start(args):
    """(configuration, port), or raises ConfigError / BusUnavailable: all that is wrong
    with the input, found before anything is sent."""
    config = cfgmod.load(args.config)
    g = config.geometry
    if args.cable_length_m is not None and not g.cable_length_min_m <= args.cable_length_m <= g.cable_length_max_m:
        raise cfgmod.ConfigError([f"--cable-length-m {args.cable_length_m:g}: outside the plausible cable "
                                  f"[{g.cable_length_min_m:g}, {g.cable_length_max_m:g}] m of [geometry]"],
                                 args.config)
    if not args.dry_run and (problem := unwritable(args.config)):
        raise cfgmod.ConfigError([problem], args.config)
    return config, open_bus(bus_from_arguments(args, config.bus.bus_config()))


def listen(port, config: cfgmod.Config, cal: Calibrator, *, lockstep: bool = False, timeout_s: float = 120.0,
           say=print, codec: Codec | None = None) -> str | None:
    """SYNC out every period, the sensor frames in, the calibrator fed until it is
    done; returns why it could not finish, or None."""
    codec = codec or Codec()
    rx = make_receiver(codec, config)
    syncs = [Packer(codec).pack("SYNC", Sync(c)) for c in range(1, 241)]
    silent_limit, limit = round(SILENT_S / PERIOD_S), round(timeout_s / PERIOD_S)
    silent, period, deadline = 0, 0, time.monotonic()
    while cal.phase != "done":
        if period >= limit:
            return f"not done after {timeout_s:g} s ({cal.phase} phase)"
        port.send(syncs[period % 240])
        period += 1
        deadline = time.monotonic() + 0.25 if lockstep else max(deadline + PERIOD_S, time.monotonic())
        while (remaining := deadline - time.monotonic()) > 0:
            msg = port.recv(remaining)
            if msg is not None:
                rx.feed(msg)
            if lockstep and rx["CABLE_ANGLE"].fresh and rx["WINCH_SENSOR"].fresh:
                break
        if rx.foreign_this_cycle:
            return ("another node sends SYNC or drive commands: stop the firmware first "
                    "(systemctl stop crane-firmware@CHANNEL)")
        angle, winch, accel = (rx[n].latest if rx[n].fresh else None
                               for n in ("CABLE_ANGLE", "WINCH_SENSOR", "ACCELEROMETER"))
        silent = 0 if angle is not None else silent + 1
        if silent > silent_limit:
            return f"no CABLE_ANGLE frame for {SILENT_S:g} s: is the angle sensor node on the bus?"
        rx.tick()
        cal.add(angle, winch, accel)
        for line in cal.events:
            say(f"{PROG}: {line}")
        cal.events.clear()
    return None


def _set(container, values: dict, stamp: str) -> None:
    for key, value in values.items():
        if isinstance(value, dict):
            if key not in container:
                container[key] = tomlkit.table()
            _set(container[key], value, stamp)
            continue
        item = tomlkit.item(value)
        if not isinstance(container, InlineTable):
            item.comment(stamp)
        container[key] = item


def updated_toml(text: str, overrides: dict, stamp: str = PROG) -> str:
    """The TOML text with the measured keys set (tables made where missing), the rest
    of it, comments included, as it was."""
    doc = tomlkit.parse(text)
    for section, values in overrides.items():
        if section not in doc:
            doc[section] = tomlkit.table(is_super_table=all(isinstance(v, dict) for v in values.values()))
        _set(doc[section], values, stamp)
    return tomlkit.dumps(doc)


def rounded(overrides: dict) -> dict:
    """The values as written: far finer than they are measured, not 17 digits."""
    digits = {"hall_offset_rad": 6, "hall_gain": 5, "hall_offset_m": 5}
    return {k: rounded(v) if isinstance(v, dict) else round(float(v), digits.get(k, 6)) for k, v in overrides.items()}


def write_site(path: str | Path, result: CalibrationResult) -> None:
    """Write the measured keys into the site file, atomically, after checking that the
    new text loads (validated); raises ConfigError (nothing written) if it does not."""
    path = Path(path)
    stamp = f"{PROG} {datetime.date.today().isoformat()}"
    text = updated_toml(path.read_text(encoding="utf-8-sig"), rounded(result.overrides()), stamp)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".toml", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        cfgmod.load(tmp)
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        config, port = _start(args)
    except (cfgmod.ConfigError, BusUnavailable) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    settings = CalibrationSettings(still_s=args.still_s, swing_s=args.swing_s, tape_length_m=args.cable_length_m,
                                   residual_max_deg=3 * config.kalman.hall_noise_deg)
    cal = Calibrator(settings)
    print(f"{PROG}: on {port.config.describe()}: let the payload hang still for {args.still_s:g} s"
          + ("" if args.cable_length_m else " (no --cable-length-m: the Hall length offset is left as it is)"),
          flush=True)
    try:
        why = listen(port, config, cal, lockstep=args.lockstep, timeout_s=args.timeout,
                     say=lambda line: print(line, flush=True))
    finally:
        port.close()
    if why:
        print(f"{PROG}: {why}", file=sys.stderr)
        return 1
    result = cal.result
    for line in result.table():
        print(line)
    if not result.ok:
        print(f"{PROG}: refused, nothing written: " + "; ".join(result.problems), file=sys.stderr)
        return 1
    if args.dry_run:
        print(f"{PROG}: dry run: {args.config} not written")
        return 0
    try:
        write_site(args.config, result)
    except (cfgmod.ConfigError, OSError) as exc:
        print(f"{PROG}: {args.config}: not written: {exc}", file=sys.stderr)
        return 1
    keys = "[angle_sensor.x], [angle_sensor.y] hall_offset_rad, hall_gain" + (
        ", [winch] hall_offset_m" if result.length_offset_m is not None else "")
    print(f"{PROG}: wrote {keys} to {args.config}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
