"""Every frame type back to back between two processes, over every bus here.

On CI, udp_multicast in a namespace and socketcan on vcan0 under user-mode
Linux must really run; elsewhere a missing bus skips with its reason.
"""
import json
import subprocess
import sys

import pytest
from conftest import must_run_on_ci

from drivers import netns, uml
from drivers.bus import network_interfaces
from drivers.frames import FRAME_TYPES
from drivers.selftest import run_threads_virtual

ROUNDS = 5


def _check(result):
    n = len(FRAME_TYPES)  # every frame of the DBC, the CANopen ones (NMT, SDO, EMCY, heartbeats) too
    assert result["frame_types"] == n == 36
    assert result["sent"] == n * ROUNDS
    assert result["failed"] == 0, result["per_frame"]
    assert all(s["ok"] == ROUNDS for s in result["per_frame"].values())
    assert result["echo"]["echoed"] == n * ROUNDS
    assert result["echo"]["errors"] == {} and result["probe_receive_errors"] == {}


def _selftest(interface, channel=None):
    cmd = [sys.executable, "-m", "drivers.selftest", "--interface", interface,
           "--spawn-echo", "--rounds", str(ROUNDS), "--json", "--reply-timeout", "5"]
    return cmd + (["--channel", channel] if channel else [])


def test_virtual_bus_in_one_process():
    result = run_threads_virtual(ROUNDS, 2.0)
    _check(result)


def test_udp_multicast_in_a_loopback_only_namespace():
    ok, why = netns.available()
    must_run_on_ci(ok, why)
    with netns.namespace("crane-test") as ns:
        proc = subprocess.run(netns.exec_argv(ns, _selftest("udp_multicast")),
                              capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result["processes"] == 2
    _check(result)


def test_socketcan_on_host_vcan0():
    if "vcan0" not in network_interfaces():
        pytest.skip("no vcan0 on this host (the kernel has no CAN support here)")
    proc = subprocess.run(_selftest("socketcan", "vcan0"), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    _check(json.loads(proc.stdout.splitlines()[-1]))


def test_socketcan_on_real_vcan0_under_user_mode_linux():
    ok, why = uml.available()
    must_run_on_ci(ok, why)
    result = uml.run(_selftest("socketcan", "vcan0"), timeout_s=300)
    assert result.returncode == 0, result.stderr + result.console[-2000:]
    data = json.loads(result.stdout.splitlines()[-1])
    assert data["bus"] == "socketcan:vcan0" and data["processes"] == 2
    _check(data)
