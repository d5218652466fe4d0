"""Bus self-test: every frame of the DBC, back to back between two processes.

    python -m drivers.selftest --auto
    python -m drivers.selftest --interface udp_multicast --spawn-echo
    python -m drivers.selftest --interface socketcan --channel vcan0 --spawn-echo

A probe sends each frame (random contents within the DBC's ranges, packed with
counter and CRC); an echo process receives it through the receive checks,
packs the decoded contents again and sends them back; the probe checks the
echo through its own receive checks against what it sent. ``--auto`` takes
the best bus the machine has: vcan0 if it exists, else udp_multicast in a
private loopback-only namespace when root, else python-can's virtual bus in
one process (two threads), and says which.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import asdict

import can

from . import netns
from .bus import UDP_MULTICAST_GROUP, BusConfig, BusUnavailable, CanPort, open_bus
from .codec import Codec, Packer
from .receiver import Receiver

#: Identifier outside the DBC that tells the echo to report and stop.
END_ID = 0x7FF


def sample_frames(codec: Codec, seed: int) -> dict[str, object]:
    """One frame of every type with random contents inside the DBC's ranges."""
    rng = random.Random(seed)
    frames = {}
    for spec in codec.specs.values():
        values = {}
        for name in spec.fields:
            signal = spec.message.get_signal_by_name(name)
            if signal.scale == 1 and signal.offset == 0 and not signal.is_float:
                values[name] = rng.randint(int(signal.minimum), int(signal.maximum))
            else:
                values[name] = rng.uniform(signal.minimum, signal.maximum)
        frames[spec.name] = spec.frame_type(**values)
    return frames


def _all_sources(codec: Codec) -> Receiver:
    return Receiver(codec, {name: 1_000_000 for name in codec.specs})


def run_echo(port: CanPort, codec: Codec, idle_timeout_s: float = 60.0) -> dict:
    """Echo every good frame until END_ID arrives; returns the receive counters."""
    receiver, packer = _all_sources(codec), Packer(codec)
    echoed = 0
    last = time.monotonic()
    while time.monotonic() - last < idle_timeout_s:
        msg = port.recv(0.5)
        if msg is None:
            continue
        last = time.monotonic()
        if msg.arbitration_id == END_ID:
            break
        name = receiver.feed(msg)
        if name is not None:
            port.send(packer.pack(name, receiver[name].latest))
            echoed += 1
    return {"echoed": echoed,
            "errors": {n: asdict(m.health) for n, m in receiver.monitors.items()
                       if m.health.errors()},
            "unknown_ids": receiver.counters.unknown_ids}


def run_probe(port: CanPort, codec: Codec, rounds: int, reply_timeout_s: float,
              seed: int = 1) -> dict:
    receiver, packer = _all_sources(codec), Packer(codec)
    per_frame = {name: {"sent": 0, "ok": 0, "mismatch": 0, "lost": 0} for name in codec.specs}
    rtts_us = []
    for r in range(rounds):
        for name, frame in sample_frames(codec, seed + r).items():
            msg = packer.pack(name, frame)
            expected, _ = codec.decode(codec.specs[name], msg.data)
            stats = per_frame[name]
            stats["sent"] += 1
            t0 = time.perf_counter()
            port.send(msg)
            deadline = t0 + reply_timeout_s
            while True:
                reply = port.recv(max(0.0, deadline - time.perf_counter()))
                if reply is None:
                    stats["lost"] += 1
                    break
                if reply.arbitration_id != msg.arbitration_id:
                    continue
                rtts_us.append((time.perf_counter() - t0) * 1e6)
                got = receiver.feed(reply)
                stats["ok" if got == name and receiver[name].latest == expected else "mismatch"] += 1
                break
    failed = sum(s["sent"] - s["ok"] for s in per_frame.values())
    return {
        "frame_types": len(per_frame), "rounds": rounds,
        "sent": sum(s["sent"] for s in per_frame.values()), "failed": failed,
        "per_frame": per_frame,
        "rtt_p50_us": statistics.median(rtts_us) if rtts_us else None,
        "rtt_max_us": max(rtts_us) if rtts_us else None,
        "probe_receive_errors": {n: asdict(m.health) for n, m in receiver.monitors.items()
                                 if m.health.errors()},
    }


def _end(port: CanPort) -> None:
    port.send(can.Message(arbitration_id=END_ID, data=b"", is_extended_id=False))


def run_two_processes(config: BusConfig, rounds: int, reply_timeout_s: float) -> dict:
    """Probe here, echo in a child process on the same bus."""
    codec = Codec()
    echo = subprocess.Popen(
        [sys.executable, "-m", "drivers.selftest", "--role", "echo",
         "--interface", config.interface, "--channel", config.channel],
        stdout=subprocess.PIPE, text=True)
    try:
        ready = echo.stdout.readline().strip()
        if ready != "READY":
            raise BusUnavailable(f"echo process did not start: {ready or echo.wait()}")
        with open_bus(config) as port:
            result = run_probe(port, codec, rounds, reply_timeout_s)
            _end(port)
            out, _ = echo.communicate(timeout=30)
        result["echo"] = json.loads(out)
        result["processes"] = 2
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    return result


def run_threads_virtual(rounds: int, reply_timeout_s: float) -> dict:
    """Both ends in this process on python-can's virtual bus (no kernel bus here)."""
    codec = Codec()
    config = BusConfig("virtual", "crane-selftest")
    echo_port, probe_port = open_bus(config), open_bus(config)
    echo_result: dict = {}
    thread = threading.Thread(target=lambda: echo_result.update(run_echo(echo_port, codec)))
    thread.start()
    try:
        result = run_probe(probe_port, codec, rounds, reply_timeout_s)
        _end(probe_port)
        thread.join(30)
    finally:
        echo_port.close()
        probe_port.close()
    result["echo"] = echo_result
    result["processes"] = 1
    return result


def _print_report(result: dict, bus: str) -> None:
    print(f"{'frame':16} {'sent':>5} {'ok':>5} {'bad':>5} {'lost':>5}")
    for name, s in result["per_frame"].items():
        print(f"{name:16} {s['sent']:5d} {s['ok']:5d} {s['mismatch']:5d} {s['lost']:5d}")
    rtt = result["rtt_p50_us"]
    print(f"round trip p50 {rtt:.0f} us, max {result['rtt_max_us']:.0f} us" if rtt else "no round trips")
    print(f"selftest over {bus} ({result['processes']} process(es)): "
          f"{result['frame_types']} frame types x {result['rounds']} rounds, "
          f"{result['sent'] - result['failed']} ok, {result['failed']} failed")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.selftest", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--interface", default="socketcan")
    parser.add_argument("--channel", default=None,
                        help=f"default vcan0 for socketcan, {UDP_MULTICAST_GROUP} for udp_multicast")
    parser.add_argument("--role", choices=("probe", "echo"), default="probe")
    parser.add_argument("--spawn-echo", action="store_true", help="start the echo process too")
    parser.add_argument("--auto", action="store_true", help="pick the best bus of this machine")
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--reply-timeout", type=float, default=2.0, help="seconds per frame")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    channel = args.channel or {"socketcan": "vcan0", "udp_multicast": UDP_MULTICAST_GROUP,
                               "virtual": "crane-selftest"}.get(args.interface, "can0")
    config = BusConfig(args.interface, channel)
    try:
        if args.role == "echo":
            with open_bus(config) as port:
                print("READY", flush=True)
                print(json.dumps(run_echo(port, Codec())), flush=True)
            return 0
        if args.auto:
            how, why = netns.best_bus()
            print(f"bus: {why}", flush=True)
            if how == "netns":
                with netns.namespace("crane-selftest") as ns:
                    cmd = [sys.executable, "-m", "drivers.selftest", "--interface", "udp_multicast",
                           "--spawn-echo", "--rounds", str(args.rounds)] + (["--json"] if args.json else [])
                    return subprocess.call(netns.exec_argv(ns, cmd), env=os.environ)
            if how == "vcan0":
                config = BusConfig("socketcan", "vcan0")
            else:
                result = run_threads_virtual(args.rounds, args.reply_timeout)
                return _finish(result, "virtual", args.json)
        if args.spawn_echo:
            result = run_two_processes(config, args.rounds, args.reply_timeout)
        else:
            with open_bus(config) as port:
                result = run_probe(port, Codec(), args.rounds, args.reply_timeout)
                _end(port)
            result["processes"] = 1
        return _finish(result, config.describe(), args.json)
    except BusUnavailable as exc:
        print(f"selftest: {exc}", file=sys.stderr)
        return 2


def _finish(result: dict, bus: str, as_json: bool) -> int:
    result["bus"] = bus
    if as_json:
        print(json.dumps(result))
    else:
        _print_report(result, bus)
    return 0 if result["failed"] == 0 and result["sent"] > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
