"""The drives brought up before the loop: the firmware as the drives' NMT master.

``start_drives`` runs once, before the 2 ms loop starts (never inside it): for each
drive NMT reset communication and its boot-up awaited, its identity 0x1018 read and
checked against the EDS, its configuration written by SDO (PDO mapping and
transmission types, mode of operation, quick stop option, 0x6007, its heartbeat and
its consumer time of the firmware's) and read back, then NMT start for all
(``drivers.canopen_master.CanopenMaster``). The ``canopen`` library runs on the
service's own bus for the duration, with its notifier thread; both are gone when the
loop starts, which then consumes the drives' heartbeats and EMCYs itself (the cycle's
supervision), and sends the firmware's heartbeat.
"""
from __future__ import annotations

import can
import canopen

from drivers import canopen_plan as plan
from drivers.canopen_master import CanopenMaster, DriveConfig, Identity

from .config import Config

MODES = {"cyclic_sync_velocity": plan.MODE_CYCLIC_SYNC_VELOCITY, "profile_velocity": plan.MODE_PROFILE_VELOCITY}


def drive_config(config: Config) -> DriveConfig:
    """What start-up writes into every drive, from the site's [drives] section."""
    d = config.drives
    return DriveConfig(mode=MODES[d.mode], heartbeat_timeout_ms=round(d.heartbeat_timeout_s * 1000))


class _Sender:
    """What the library sends goes through the service's port (on udp_multicast it tags
    its frames, so that their echo is not taken for another node's)."""

    def __init__(self, port):
        self.port = port

    def send(self, msg: can.Message, timeout=None) -> None:
        self.port.send(msg)


def start_drives(port, config: Config, say=print) -> dict[int, Identity]:
    """Boot, check, configure and start the three drives on ``port`` (a
    ``drivers.bus.CanPort``); raises ``drivers.canopen_master.StartupError`` (its message
    names the drive and why)."""
    d = config.drives
    network = canopen.Network(_Sender(port))
    network.notifier = can.Notifier(port.bus, network.listeners, 0.05)
    master = CanopenMaster(network, eds=d.eds or None, config=drive_config(config), sdo_timeout_s=d.sdo_timeout_s)
    try:
        identities = master.start_up(boot_timeout_s=d.boot_timeout_s, heartbeat=False)
    finally:
        master.close()
        network.notifier.stop(0.5)
        network.notifier = None
    for node, ident in identities.items():
        say(f"crane-firmware: {master.name(node)}: {ident}; configured, operational")
    return identities
