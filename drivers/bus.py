"""Open a CAN bus from configuration, and a small send/receive boundary."""
from __future__ import annotations

import errno
import os
import socket
import time
from dataclasses import dataclass

import can

from .cli import bitrate

#: the python-can interfaces the product runs on: SocketCAN (the crane PC's can0, a
#: bench's vcan0; a USB adapter with a kernel driver shows up as a SocketCAN device),
#: and the two test buses. Others need arguments of their own (socketcand a host and
#: port, serial adapters a device) that the configuration has no way to give, and the
#: systemd unit allows CAN sockets and no devices.
INTERFACES = ("socketcan", "udp_multicast", "virtual")

#: Multicast group python-can uses for IPv4 (any 239.x.y.z would do).
UDP_MULTICAST_GROUP = "239.74.163.2"


class BusUnavailable(RuntimeError):
    """The bus cannot be opened here; the message says why and what to do."""


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which bus: a python-can interface (one of INTERFACES) and channel.

    ``bitrate_bps`` is the bus's bit rate as configured; none of the interfaces
    sets it (a SocketCAN device gets it from ``ip link``, the virtual buses have none).
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate_bps: int = 1_000_000

    def describe(self) -> str:
        return f"{self.interface}:{self.channel}"


def add_bus_arguments(parser) -> None:
    """The bus arguments every program of the product shares (argparse)."""
    parser.add_argument("--interface", choices=INTERFACES, help="python-can interface: " + ", ".join(INTERFACES))
    parser.add_argument("--channel", help=f"channel (can0, vcan0; {UDP_MULTICAST_GROUP} for udp_multicast)")
    parser.add_argument("--bitrate", type=bitrate, help="bit/s of the bus, 10000 to 1000000 (default 1000000; "
                                                         "SocketCAN takes it from ip link)")


def bus_from_arguments(args, default: BusConfig) -> BusConfig:
    """The bus the arguments name, the rest from ``default`` (a configuration's bus)."""
    interface = args.interface or default.interface
    channel = args.channel
    if channel is None:
        channel = default.channel if interface == default.interface else {
            "udp_multicast": UDP_MULTICAST_GROUP, "virtual": "crane"}.get(interface, "can0")
    return BusConfig(interface, channel, args.bitrate or default.bitrate_bps)


def network_interfaces() -> list[str]:
    """Names of the network interfaces of the current network namespace."""
    return sorted(name for _, name in socket.if_nameindex())


def loopback_only() -> bool:
    """True inside a network namespace whose only interface is loopback."""
    return network_interfaces() == ["lo"]


def _check_udp_multicast() -> None:
    others = [n for n in network_interfaces() if n != "lo"]
    if others:
        raise BusUnavailable(
            "udp_multicast refused: this network namespace has interfaces other than "
            f"loopback ({', '.join(others)}), so its datagrams could leave the machine. "
            "Run inside a loopback-only namespace: "
            "python -m drivers.netns up NAME; ip netns exec NAME ...")


def _check_socketcan(channel: str) -> None:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        raise BusUnavailable(
            "socketcan: this kernel has no CAN support (AF_CAN). Use a kernel with can and "
            "vcan, or run under user-mode Linux: python -m drivers.uml -- COMMAND") from None
    if channel not in network_interfaces():
        hint = " (create it: make vcan, as root)" if channel.startswith("vcan") else ""
        raise BusUnavailable(f"socketcan: no CAN interface {channel!r}{hint}")


def open_bus(config: BusConfig) -> CanPort:
    """Open the configured bus, or raise BusUnavailable with a clear message."""
    kwargs: dict = {}
    if config.interface not in INTERFACES:
        raise BusUnavailable(f"{config.describe()}: cannot open: the product runs on "
                             f"{', '.join(INTERFACES)}, not {config.interface!r}")
    if config.interface == "udp_multicast":
        _check_udp_multicast()
        kwargs["fd"] = False
    elif config.interface == "socketcan":
        _check_socketcan(config.channel)
    try:
        bus = can.Bus(interface=config.interface, channel=config.channel, **kwargs)
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as exc:
        raise BusUnavailable(f"{config.describe()}: cannot open: {exc}") from None
    return CanPort(bus, config)


class CanPort:
    """Send and receive, nothing else; counts what could not be sent or read.

    python-can's udp_multicast hands a bus its own datagrams back (multicast
    loopback must stay on for the other processes of the host to hear them),
    whereas a CAN controller does not echo: frames sent through this port are
    tagged with a per-port channel name and dropped when they come back.
    """

    def __init__(self, bus: can.BusABC, config: BusConfig):
        self.bus = bus
        self.config = config
        self.send_errors = 0
        self.receive_errors = 0
        self._own_tag = (f"udp-{os.getpid()}-{id(self):x}"
                         if config.interface == "udp_multicast" else None)

    def send(self, msg: can.Message) -> bool:
        if self._own_tag is not None:
            msg.channel = self._own_tag
        try:
            self.bus.send(msg)
            return True
        except (can.CanError, OSError) as exc:
            # A full transmit queue (ENOBUFS) is an overload, not a reason to die.
            if isinstance(exc, OSError) and exc.errno not in (errno.ENOBUFS, errno.EAGAIN):
                raise
            self.send_errors += 1
            return False

    def recv(self, timeout_s: float | None) -> can.Message | None:
        """The next frame from another node, or None after ``timeout_s``."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                msg = self.bus.recv(remaining)
            except can.CanOperationError:
                # an undecodable datagram or a driver hiccup: counted, never raised
                self.receive_errors += 1
                msg = None
            if msg is not None and (self._own_tag is None or msg.channel != self._own_tag):
                return msg
            if msg is None and deadline is not None and time.monotonic() >= deadline:
                return None
            # our own frame come back (or an early wake-up): read on, without waiting
            # past the deadline, so a zero timeout still drains what is queued

    def close(self) -> None:
        self.bus.shutdown()

    def __enter__(self) -> CanPort:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
