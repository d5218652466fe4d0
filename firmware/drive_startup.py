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

``DriveRecovery`` configures a drive again while the loop runs (one that reset mid-run,
on the operator's fault reset, asked by the cycle): its own thread and queue run the
SDO transfers and the NMT start; the loop only hands it the drives' SDO answers it
receives and reads back what happened, never waiting for it.
"""
from __future__ import annotations

import queue
import threading

import can
import canopen

from drivers import canopen_plan as plan
from drivers.canopen_master import CanopenMaster, DriveConfig, Identity, StartupError

from .config import Config

MODES = {"cyclic_sync_velocity": plan.MODE_CYCLIC_SYNC_VELOCITY, "profile_velocity": plan.MODE_PROFILE_VELOCITY}


def drive_config(config: Config) -> DriveConfig:
    """What start-up writes into every drive, from the site's [drives] section."""
    d = config.drives
    return DriveConfig(mode=MODES[d.mode], heartbeat_timeout_ms=round(d.heartbeat_timeout_s * 1000),
                       consumer_heartbeat_ms=round(d.drive_consumer_s * 1000),
                       quick_stop_deceleration={node: round(d.quick_stop_deceleration_mps2 * d.counts_per_m(axis))
                                                for axis, node in plan.DRIVE_NODES.items()})


class PortSender:
    """What the library sends goes through the service's port (on udp_multicast it tags
    its frames, so that their echo is not taken for another node's); ``recorder``
    (the black box's, ``recorder(msg, sent)``) keeps them, so that a field trace has the
    master's SDO and NMT traffic too."""

    def __init__(self, port, recorder=None):
        self.port = port
        self.recorder = recorder

    def send(self, msg: can.Message, timeout=None) -> None:
        self.port.send(msg)
        if self.recorder is not None:
            self.recorder(msg, True)


def start_drives(port, config: Config, say=print) -> dict[int, Identity]:
    """Boot, check, configure and start the three drives on ``port`` (a
    ``drivers.bus.CanPort``); raises ``drivers.canopen_master.StartupError`` (its message
    names the drive and why)."""
    d = config.drives
    network = canopen.Network(PortSender(port))
    network.notifier = can.Notifier(port.bus, network.listeners, 0.05)
    master = CanopenMaster(network, eds=d.eds or None, config=drive_config(config), sdo_timeout_s=d.sdo_timeout_s)
    try:
        identities = master.start_up(boot_timeout_s=d.boot_timeout_s, heartbeat=False)
    except StartupError:
        raise
    except Exception as exc:  # noqa: BLE001 - an EDS that does not fit the drive, a library error: one clear error
        raise StartupError(f"{type(exc).__name__}: {exc}") from exc
    finally:
        master.close()
        network.notifier.stop(0.5)
        network.notifier = None
    for node, ident in identities.items():
        say(f"crane-firmware: {master.name(node)}: {ident}; configured, operational")
    return identities


class DriveRecovery:
    """Drives configured again while the loop runs, on a background thread.

    ``request(axes)`` queues the work (the cycle's ``reconfigure``: a drive that reset
    mid-run, on the operator's fault reset); the thread checks each drive's identity,
    writes its configuration by SDO and reads it back, then sends its NMT start
    (``CanopenMaster.recover``). The loop hands it every frame it receives (``notify``:
    a set lookup; only the drives' SDO answers go on) and takes its reports with
    ``events()``, never blocking. ``sender``: what the library sends (the service's port,
    or the lockstep's simulator)."""

    def __init__(self, sender, config: Config, threaded: bool = True,
                 identities: dict[int, Identity] | None = None):
        d = config.drives
        #: each drive's identity at start-up (node -> Identity): another after a reset is refused
        self.identities = dict(identities or {})
        self.network = canopen.Network(sender)  # no notifier: the loop hands it the answers
        self.master = CanopenMaster(self.network, eds=d.eds or None, config=drive_config(config),
                                    sdo_timeout_s=d.sdo_timeout_s)
        self._answers = frozenset(plan.SDO_TX_BASE + n for n in plan.DRIVE_NODES.values())
        self._work: queue.SimpleQueue = queue.SimpleQueue()
        self._reports: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name="drive-recovery", daemon=True)
            self._thread.start()

    def request(self, axes) -> None:
        if self._thread is None:
            self._recover(axes)  # (lockstep: at once, the simulator answers in the call)
        else:
            self._work.put(tuple(axes))

    def notify(self, msg: can.Message) -> None:
        if msg.arbitration_id in self._answers:
            self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)

    def poll(self) -> tuple[list[str], frozenset, frozenset]:
        """What happened since the last call: (its reports in words, the axes configured
        again, the axes it failed to configure); never blocks."""
        texts, done, failed = [], set(), set()
        while not self._reports.empty():
            axis, ok, text = self._reports.get_nowait()
            texts.append(text)
            (done if ok else failed).add(axis)
        return texts, frozenset(done), frozenset(failed)

    def _run(self) -> None:
        while (axes := self._work.get()) is not None:
            self._recover(axes)

    def _recover(self, axes) -> None:
        for axis in axes:
            node = plan.DRIVE_NODES[axis]
            try:
                ident = self.master.recover(node, self.identities.get(node))
                self._reports.put((axis, True, f"{self.master.name(node)}: {ident}; configured again, NMT start sent"))
            except StartupError as exc:
                self._reports.put((axis, False, f"drive {axis}: configuring it again failed: {exc}"))
            except Exception as exc:  # noqa: BLE001 - a vendor's EDS that does not fit its drive, a library error:
                # said, and the worker lives on for the next request (a dead thread would lapse every reset)
                self._reports.put((axis, False, f"drive {axis}: configuring it again failed: "
                                                f"{type(exc).__name__}: {exc}"))

    def close(self) -> None:
        if self._thread is not None:
            self._work.put(None)
            self._thread.join(2.0)
            self._thread = None
        self.master.close()
