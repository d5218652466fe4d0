"""Opening buses: refusals with clear messages, and the virtual bus."""
import socket

import can
import pytest

from drivers import bus as busmod
from drivers.bus import BusConfig, BusUnavailable, open_bus


def test_udp_multicast_is_refused_outside_a_loopback_only_namespace(monkeypatch):
    monkeypatch.setattr(busmod, "network_interfaces", lambda: ["eth0", "lo"])
    with pytest.raises(BusUnavailable, match="loopback"):
        open_bus(BusConfig("udp_multicast", busmod.UDP_MULTICAST_GROUP))


@pytest.mark.skipif(busmod.loopback_only(), reason="this namespace is loopback-only")
def test_udp_multicast_is_refused_on_this_host():
    with pytest.raises(BusUnavailable, match="udp_multicast refused"):
        open_bus(BusConfig("udp_multicast", busmod.UDP_MULTICAST_GROUP))


def _has_af_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except (OSError, AttributeError):
        return False


@pytest.mark.skipif(_has_af_can(), reason="this kernel has CAN support")
def test_socketcan_without_kernel_support_says_so():
    with pytest.raises(BusUnavailable, match="no CAN support"):
        open_bus(BusConfig("socketcan", "vcan0"))


@pytest.mark.skipif(not _has_af_can(), reason="this kernel has no CAN support")
def test_socketcan_missing_interface_says_so():
    with pytest.raises(BusUnavailable, match="no CAN interface"):
        open_bus(BusConfig("socketcan", "vcan97"))


def test_virtual_bus_sends_and_receives():
    cfg = BusConfig("virtual", "test-bus-virtual")
    with open_bus(cfg) as a, open_bus(cfg) as b:
        assert a.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        got = b.recv(1.0)
        assert got is not None and got.arbitration_id == 0x80
        assert a.recv(0.05) is None  # a bus does not hear itself


def test_unknown_interface_is_a_clear_error():
    with pytest.raises(BusUnavailable, match="cannot open"):
        open_bus(BusConfig("no_such_interface", "x"))
