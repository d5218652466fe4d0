"""The firmware's CANopen NMT master for the drives (issue 16).

It lives in ``drivers`` rather than ``firmware`` because it is bus plumbing that the
firmware service and the ``crane-drives`` tool share, and it never runs inside the 2 ms
period: ``start_up`` is blocking SDO traffic before the cycle starts, and afterwards
only the library's notifier thread (heartbeat and EMCY consumers) and one monitor
thread (heartbeat timeouts) run. The cycle reads ``health()``, a snapshot under a lock.

Start-up, per drive: NMT reset communication, wait for the boot-up (a timeout names
the node), read the identity 0x1018 and log it, check vendor and product against the
EDS (one error on a mismatch), configure by SDO (PDO mapping and transmission types,
0x6060, 0x605A, 0x6007, 0x1017, 0x1016), read every written value back; then NMT
operational for all. SDO aborts are reported with their code in words.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field, replace

import canopen
from canopen.emcy import EmcyError
from canopen.nmt import NMT_STATES
from canopen.sdo import SdoAbortedError, SdoCommunicationError, SdoVariable

from . import canopen_plan as plan

logger = logging.getLogger(__name__)

#: the EMCYs kept per drive in its health (the latest)
EMCY_KEPT = 16

ERROR_REGISTER_BITS = ("generic", "current", "voltage", "temperature", "communication",
                       "device profile", "reserved", "manufacturer-specific")


class StartupError(RuntimeError):
    """The drives could not be brought up; the message names the node and why."""


class BootTimeout(StartupError):
    pass


class IdentityMismatch(StartupError):
    pass


class ConfigurationError(StartupError):
    pass


def abort_text(code: int) -> str:
    """An SDO abort code in words, as CiA 301 lists them."""
    return f"SDO abort 0x{code:08X}: {SdoAbortedError.CODES.get(code, 'unknown abort code')}"


def error_register_text(register: int) -> str:
    bits = [name for bit, name in enumerate(ERROR_REGISTER_BITS) if register >> bit & 1]
    return ", ".join(bits) if bits else "no error"


def emcy_text(code: int, register: int) -> str:
    """An EMCY in words: its code's class (the library's table) and the error register."""
    what = EmcyError(code, register, b"", 0.0).get_desc() or "unknown"
    return f"EMCY 0x{code:04X} ({what}), error register 0x{register:02X} ({error_register_text(register)})"


#: CiA 402 device states from the status word: (mask, value, name), first match
_CIA402_STATES = ((0x4F, 0x00, "not ready to switch on"), (0x4F, 0x40, "switch on disabled"),
                  (0x6F, 0x21, "ready to switch on"), (0x6F, 0x23, "switched on"),
                  (0x6F, 0x27, "operation enabled"), (0x6F, 0x07, "quick stop active"),
                  (0x4F, 0x0F, "fault reaction active"), (0x4F, 0x08, "fault"))


def cia402_state(status_word: int) -> str:
    """The CiA 402 device state a status word shows."""
    return next((name for mask, value, name in _CIA402_STATES if status_word & mask == value), "unknown")


def nmt_state_text(state: int) -> str:
    return "BOOT-UP" if state == 0 else NMT_STATES.get(state, f"unknown state {state}")


@dataclass(frozen=True, slots=True)
class Identity:
    vendor: int
    product: int
    revision: int
    serial: int

    def __str__(self) -> str:
        return (f"vendor 0x{self.vendor:08X}, product 0x{self.product:08X}, "
                f"revision 0x{self.revision:08X}, serial {self.serial}")


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """What start-up writes into every drive (the network plan's values by default)."""

    mode: int = plan.MODE_CYCLIC_SYNC_VELOCITY
    quick_stop_option: int = plan.DRIVE_QUICK_STOP_OPTION
    abort_option: int = plan.DRIVE_ABORT_OPTION
    producer_heartbeat_ms: int = plan.DRIVE_HEARTBEAT_MS
    consumer_heartbeat_ms: int = plan.DRIVE_CONSUMER_MS  # of the firmware's heartbeat
    firmware_node: int = plan.FIRMWARE_NODE
    tpdo2: bool = plan.TPDO2_ENABLED
    transmission_type: int = plan.TRANSMISSION_SYNC
    #: the firmware's consumer time of each drive's heartbeat
    heartbeat_timeout_ms: int = plan.FIRMWARE_CONSUMER_MS
    #: 0x6085 in counts/s^2 (the site's quick stop deceleration times its counts per metre), one
    #: for every drive or one per node ({node: counts/s^2}); None leaves the drive's
    quick_stop_deceleration: int | dict | None = None

    def quick_stop_for(self, node: int) -> int | None:
        q = self.quick_stop_deceleration
        return q.get(node) if isinstance(q, dict) else q


@dataclass(frozen=True, slots=True)
class DriveHealth:
    """What the firmware's supervision reads of one drive."""

    node: int
    nmt_state: str = "UNKNOWN"
    last_heartbeat: float | None = None
    heartbeat_lost: bool = False
    #: a boot-up seen after start-up: the drive lost its configuration
    rebooted: bool = False
    emcy: tuple[tuple[int, int, str], ...] = field(default_factory=tuple)


class CanopenMaster:
    """NMT master of the drives on a connected ``canopen.Network``."""

    def __init__(self, network: canopen.Network, drives: dict[str, int] | None = None, eds=None,
                 config: DriveConfig | None = None, clock=time.monotonic, sdo_timeout_s: float = 0.5,
                 on_event=None):
        self.network = network
        self.drives = dict(drives or plan.DRIVE_NODES)
        self.eds = str(eds or plan.drive_eds_path())
        self.config = config or DriveConfig()
        self.clock = clock
        self.sdo_timeout_s = sdo_timeout_s
        #: called (node, what) on a heartbeat loss, a reboot or an EMCY, on the thread that saw it
        self.on_event = on_event
        self.nodes: dict[int, canopen.RemoteNode] = {}
        self.identities: dict[int, Identity] = {}
        self._health: dict[int, DriveHealth] = {}
        self._boot: dict[int, threading.Event] = {}
        self._lock = threading.Lock()
        self._started = False
        self._stop = threading.Event()
        self._monitor: threading.Thread | None = None
        self._heartbeat_task = None
        for node in self.drives.values():
            remote = canopen.RemoteNode(node, self.eds)
            remote.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
            # 1 is one try: the library counts the retries down to 0 and loops for ever from 0
            remote.sdo.MAX_RETRIES = 1
            network.add_node(remote)
            self.nodes[node] = remote
            self._health[node] = DriveHealth(node)
            self._boot[node] = threading.Event()
            network.subscribe(plan.heartbeat_id(node), self._on_heartbeat)
            remote.emcy.add_callback(lambda entry, node=node: self._on_emcy(node, entry))

    def name(self, node: int) -> str:
        axis = next((a for a, n in self.drives.items() if n == node), "?")
        return f"drive {axis} (node {node})"

    # ---- consumers -------------------------------------------------------------------
    def _on_heartbeat(self, can_id, data, timestamp) -> None:
        node = can_id - plan.HEARTBEAT_BASE
        if not data:
            return
        state = data[0] & 0x7F
        event = None
        with self._lock:
            h = self._health[node]
            rebooted = h.rebooted or (state == 0 and self._started)
            if state == 0 and self._started and not h.rebooted:
                event = "rebooted"
            if h.heartbeat_lost:
                logger.info("%s: heartbeat back (%s)", self.name(node), nmt_state_text(state))
            self._health[node] = replace(h, nmt_state=nmt_state_text(state), last_heartbeat=self.clock(),
                                         heartbeat_lost=False, rebooted=rebooted)
        if state == 0:
            self._boot[node].set()
        if event:
            logger.error("%s: unexpected boot-up: it lost its configuration", self.name(node))
            self._event(node, event)

    def _on_emcy(self, node: int, entry) -> None:
        text = emcy_text(entry.code, entry.register)
        with self._lock:
            h = self._health[node]
            self._health[node] = replace(h, emcy=(h.emcy + ((entry.code, entry.register, text),))[-EMCY_KEPT:])
        (logger.info if entry.code == 0 else logger.error)("%s: %s", self.name(node), text)
        self._event(node, text)

    def _event(self, node: int, what: str) -> None:
        if self.on_event is not None:
            self.on_event(node, what)

    def check_heartbeats(self) -> list[int]:
        """Mark the drives whose heartbeat is older than the consumer time; the nodes newly lost."""
        now = self.clock()
        timeout = self.config.heartbeat_timeout_ms / 1000
        lost = []
        with self._lock:
            for node, h in self._health.items():
                if h.last_heartbeat is not None and not h.heartbeat_lost and now - h.last_heartbeat > timeout:
                    self._health[node] = replace(h, heartbeat_lost=True)
                    lost.append(node)
        for node in lost:
            logger.error("%s: heartbeat lost (none for %d ms)", self.name(node), self.config.heartbeat_timeout_ms)
            self._event(node, "heartbeat lost")
        return lost

    def _run_monitor(self) -> None:
        period = min(0.01, self.config.heartbeat_timeout_ms / 1000 / 10)
        while not self._stop.wait(period):
            self.check_heartbeats()

    def health(self, node: int | None = None):
        """A snapshot: one drive's health, or every drive's by node."""
        with self._lock:
            return self._health[node] if node is not None else dict(self._health)

    # ---- SDO with errors in words ---------------------------------------------------------
    def _entry(self, node: int, index: int, subindex: int):
        obj = self.nodes[node].sdo[index]
        return obj if isinstance(obj, SdoVariable) else obj[subindex]

    def read(self, node: int, index: int, subindex: int = 0):
        """An object's value (decoded by the EDS; an object the EDS lacks as unsigned bytes)."""
        try:
            if index not in self.nodes[node].object_dictionary:
                return int.from_bytes(self.nodes[node].sdo.upload(index, subindex), "little")
            return self._entry(node, index, subindex).raw
        except SdoAbortedError as exc:
            raise ConfigurationError(f"{self.name(node)}: reading 0x{index:04X}:{subindex:02X}: "
                                     f"{abort_text(exc.code)}") from None
        except SdoCommunicationError as exc:
            raise ConfigurationError(f"{self.name(node)}: reading 0x{index:04X}:{subindex:02X}: {exc}") from None

    def write(self, node: int, index: int, subindex: int, value: int) -> None:
        """Write an object (encoded by the EDS; one the EDS lacks as 4 bytes)."""
        try:
            if index not in self.nodes[node].object_dictionary:
                self.nodes[node].sdo.download(index, subindex, (value & 0xFFFFFFFF).to_bytes(4, "little"))
                return
            self._entry(node, index, subindex).raw = value
        except SdoAbortedError as exc:
            raise ConfigurationError(f"{self.name(node)}: writing 0x{index:04X}:{subindex:02X} = {value:#x}: "
                                     f"{abort_text(exc.code)}") from None
        except SdoCommunicationError as exc:
            raise ConfigurationError(f"{self.name(node)}: writing 0x{index:04X}:{subindex:02X}: {exc}") from None

    # ---- start-up ---------------------------------------------------------------------
    def wait_boot(self, node: int, timeout_s: float) -> None:
        """NMT reset communication to the node, then its boot-up message."""
        self._boot[node].clear()
        self.nodes[node].nmt.send_command(0x82)
        if not self._boot[node].wait(timeout_s):
            raise BootTimeout(f"{self.name(node)}: no boot-up within {timeout_s:g} s of NMT reset communication "
                              f"(powered? node ID? bit rate?)")

    def check_identity(self, node: int) -> Identity:
        ident = Identity(*(self.read(node, 0x1018, sub) for sub in (1, 2, 3, 4)))
        self.identities[node] = ident
        logger.info("%s: %s", self.name(node), ident)
        od = self.nodes[node].object_dictionary[0x1018]
        want_vendor, want_product = od[1].default, od[2].default
        if (ident.vendor, ident.product) != (want_vendor, want_product):
            raise IdentityMismatch(
                f"{self.name(node)}: identity vendor 0x{ident.vendor:08X} product 0x{ident.product:08X}, "
                f"the EDS {self.eds} describes vendor 0x{want_vendor:08X} product 0x{want_product:08X}: "
                "not the drive this configuration is for")
        return ident

    def _pdo_writes(self, node: int) -> list[tuple[int, int, int]]:
        """The SDO writes of the PDO plan, in the CiA 301 order (disable, count 0,
        entries, count, transmission type, enable)."""
        cfg = self.config
        writes: list[tuple[int, int, int]] = []

        def pdo(comm: int, cob: int, entries, enabled: bool) -> None:
            mapping = comm + 0x200
            writes.append((comm, 1, cob | 0x80000000))
            if enabled:
                writes.append((mapping, 0, 0))
                writes.extend((mapping, k, index << 16 | sub << 8 | bits) for k, (index, sub, bits) in enumerate(entries, 1))
                writes.append((mapping, 0, len(entries)))
                writes.append((comm, 2, cfg.transmission_type))
                writes.append((comm, 1, cob))

        pdo(0x1400, plan.rpdo1_id(node), plan.RPDO1_MAP, True)
        pdo(0x1401, plan.RPDO2_BASE + node, (), False)
        pdo(0x1800, plan.tpdo1_id(node), plan.TPDO1_MAP, True)
        pdo(0x1801, plan.tpdo2_id(node), plan.TPDO2_MAP, cfg.tpdo2)
        return writes

    def configure(self, node: int) -> None:
        cfg = self.config
        writes = self._pdo_writes(node) + [
            (plan.MODES_OF_OPERATION, 0, cfg.mode),
            (plan.QUICK_STOP_OPTION, 0, cfg.quick_stop_option),
            (plan.ABORT_CONNECTION_OPTION, 0, cfg.abort_option),
            (0x1017, 0, cfg.producer_heartbeat_ms),
            (0x1016, 1, cfg.firmware_node << 16 | cfg.consumer_heartbeat_ms),
        ] + ([(plan.QUICK_STOP_DECELERATION, 0, cfg.quick_stop_for(node))]
             if cfg.quick_stop_for(node) is not None else [])
        for index, sub, value in writes:
            self.write(node, index, sub, value)
        final: dict[tuple[int, int], int] = {}
        for index, sub, value in writes:
            final[(index, sub)] = value
        for (index, sub), value in final.items():
            back = self.read(node, index, sub)
            if back != value:
                raise ConfigurationError(f"{self.name(node)}: 0x{index:04X}:{sub:02X} reads back {back:#x}, "
                                         f"{value:#x} was written")
        self._local_pdos(node)
        logger.info("%s: configured (%d objects written and read back)", self.name(node), len(final))

    def _local_pdos(self, node: int) -> None:
        """The master's own view of the drive's PDOs, as just configured (no SDO)."""
        remote = self.nodes[node]
        for pdo_map, cob, entries, enabled in (
                (remote.rpdo[1], plan.rpdo1_id(node), plan.RPDO1_MAP, True),
                (remote.tpdo[1], plan.tpdo1_id(node), plan.TPDO1_MAP, True),
                (remote.tpdo[2], plan.tpdo2_id(node), plan.TPDO2_MAP, self.config.tpdo2)):
            pdo_map.clear()
            for index, sub, bits in entries:
                pdo_map.add_variable(index, sub, bits)
            pdo_map.cob_id, pdo_map.trans_type, pdo_map.enabled = cob, self.config.transmission_type, enabled
            pdo_map.subscribe()

    def start_up(self, boot_timeout_s: float = 2.0, heartbeat: bool = True) -> dict[int, Identity]:
        """Boot, check and configure every drive, then NMT operational; blocking."""
        if heartbeat:
            self.start_heartbeat(state=127)  # pre-operational while it configures
        for node in self.drives.values():
            self.wait_boot(node, boot_timeout_s)
            self.check_identity(node)
            self.configure(node)
        for node in self.drives.values():
            self.nodes[node].nmt.send_command(0x01)
        if self._heartbeat_task is not None:
            self._heartbeat_task.update([5])  # operational
        with self._lock:
            self._started = True
        self._stop.clear()
        if self._monitor is None:
            self._monitor = threading.Thread(target=self._run_monitor, name="canopen-heartbeat-monitor", daemon=True)
            self._monitor.start()
        logger.info("drives operational: %s", ", ".join(self.name(n) for n in self.drives.values()))
        return dict(self.identities)

    def recover(self, node: int, expected: Identity | None = None) -> Identity:
        """A drive that rebooted mid-run: identity, configuration and NMT start again,
        then its ``rebooted`` flag is cleared (blocking SDO: outside the 2 ms period). A
        stopped node answers no SDO: it is sent to pre-operational first. ``expected``:
        its identity at start-up; another (its serial, revision or product changed: a
        drive swapped while the crane was up) is refused, as nothing of the old drive's
        position carries over to it."""
        self.nodes[node].nmt.send_command(0x80)
        ident = self.check_identity(node)
        if expected is not None and ident != expected:
            raise IdentityMismatch(f"{self.name(node)}: {ident} now, {expected} at start-up: another drive; its "
                                   "position does not carry over (restart the service: start-up homes it)")
        self.configure(node)
        self.nodes[node].nmt.send_command(0x01)
        with self._lock:
            self._health[node] = replace(self._health[node], rebooted=False)
        logger.info("%s: recovered after its reboot", self.name(node))
        return ident

    def start_heartbeat(self, period_ms: int = plan.FIRMWARE_HEARTBEAT_MS, state: int = 5) -> None:
        """The firmware's heartbeat (python-can's periodic sender; in the integration the
        cycle should send it from its outbox, so that it stops when the cycle does)."""
        self.stop_heartbeat()
        self._heartbeat_task = self.network.send_periodic(plan.heartbeat_id(self.config.firmware_node), [state],
                                                          period_ms / 1000)

    def stop_heartbeat(self) -> None:
        if self._heartbeat_task is not None:
            self._heartbeat_task.stop()
            self._heartbeat_task = None

    def nmt(self, node: int, command: str) -> None:
        self.nodes[node].nmt.state = command

    def close(self) -> None:
        self._stop.set()
        if self._monitor is not None:
            self._monitor.join(1.0)
            self._monitor = None
        self.stop_heartbeat()
