"""Loopback-only network namespaces, where udp_multicast may be used.

    python -m drivers.netns up NAME      create NAME with only lo (multicast routed)
    python -m drivers.netns down NAME    remove it
    python -m drivers.netns exec NAME -- COMMAND...

Needs root and iproute2. The namespace has no interface but loopback, so a
multicast datagram sent in it cannot reach any network.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import uuid

DEFAULT_NAME = "crane-bench"


def available() -> tuple[bool, str]:
    """Whether namespaces can be made here, and if not, why."""
    if os.geteuid() != 0:
        return False, "creating a network namespace needs root"
    if shutil.which("ip") is None:
        return False, "iproute2 ('ip') is not installed"
    return True, ""


def best_bus() -> tuple[str, str]:
    """The best bus for two processes here: ('vcan0' | 'netns' | 'virtual', why)."""
    import socket

    if "vcan0" in {name for _, name in socket.if_nameindex()}:
        return "vcan0", "socketcan on vcan0"
    ok, why = available()
    if ok:
        return "netns", "no vcan0: udp_multicast in a private loopback-only network namespace"
    return "virtual", (f"no vcan0, and {why}: python-can's virtual bus, both ends in ONE process "
                       "on two threads (not a two-process bench)")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def up(name: str) -> None:
    _ip("netns", "add", name)
    try:
        _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", name, "link", "set", "lo", "multicast", "on")
        _ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
    except subprocess.CalledProcessError:
        down(name)
        raise


def down(name: str) -> None:
    subprocess.run(["ip", "netns", "delete", name], check=False, capture_output=True)


def exec_argv(name: str, argv: list[str]) -> list[str]:
    """The command line that runs ``argv`` inside the namespace."""
    return ["ip", "netns", "exec", name, *argv]


@contextlib.contextmanager
def namespace(prefix: str = "crane"):
    """A fresh loopback-only namespace for the duration of the block."""
    name = f"{prefix}-{uuid.uuid4().hex[:8]}"
    up(name)
    try:
        yield name
    finally:
        down(name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.netns", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    for cmd in ("up", "down"):
        p = sub.add_parser(cmd)
        p.add_argument("name", nargs="?", default=DEFAULT_NAME)
    p = sub.add_parser("exec")
    p.add_argument("name")
    p.add_argument("command", nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    ok, why = available()
    if not ok:
        print(f"netns: {why}", file=sys.stderr)
        return 2
    try:
        if args.cmd == "up":
            up(args.name)
            print(f"namespace {args.name} up (loopback only)")
        elif args.cmd == "down":
            down(args.name)
        else:
            command = args.command[1:] if args.command[:1] == ["--"] else args.command
            return subprocess.call(exec_argv(args.name, command))
    except subprocess.CalledProcessError as exc:
        print(f"netns: {' '.join(exc.cmd)}: {exc.stderr.strip()}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
