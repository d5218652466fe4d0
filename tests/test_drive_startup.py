"""The service's start-up as the drives' NMT master (firmware/drive_startup.py) against
the simulator's drives (their SDO server over the shipped EDS, hil_sim/sdo_server.py),
in one process on python-can's virtual bus: the full start-up with its read-back, and
each way it can fail with one clear error."""
import contextlib
import re
import threading
import time

import can
import pytest

from drivers import canopen_plan as plan
from drivers.bus import BusConfig, open_bus
from drivers.canopen_master import BootTimeout, ConfigurationError, IdentityMismatch
from firmware.config import Config, ConfigError, from_dict
from firmware.drive_startup import DriveRecovery, PortSender, start_drives
from hil_sim import scenario
from hil_sim.sdo_server import VALUE_RANGE, _Abort
from hil_sim.sim import OPERATIONAL, PRE_OPERATIONAL, Simulator

_channels = iter(range(1000))


class Bench:
    """The simulator's nodes answering on a virtual bus, on a thread of their own
    (``deaf``: drives that answer nothing, powered off)."""

    def __init__(self, deaf=()):
        channel = f"startup-{next(_channels)}"
        self.port = open_bus(BusConfig("virtual", channel))
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.sim = Simulator(scenario.from_dict({}))
        self.deaf = set(deaf)
        self.seen: list[str] = []
        self._stop = False
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self):
        codec = self.sim.codec
        while not self._stop:
            msg = self.bus.recv(0.02)
            if msg is None:
                continue
            spec = codec.by_id.get(msg.arbitration_id)
            self.seen.append(spec.name if spec else hex(msg.arbitration_id))
            if spec and any(spec.name.startswith(f"DRIVE_{a}_") for a in self.deaf):
                continue
            if spec and spec.name == "NMT" and self.deaf:
                # a powered-off drive hears no NMT either: the others do
                for axis, node in plan.DRIVE_NODES.items():
                    if axis not in self.deaf and msg.data[1] in (0, node):
                        for answer in self.sim._nmt_command(axis, msg.data[0]):
                            self.bus.send(answer)
                continue
            for answer in self.sim.on_frame(msg):
                self.bus.send(answer)

    def close(self):
        self._stop = True
        self._thread.join(1)
        self.port.close()
        self.bus.shutdown()


@pytest.fixture
def bench_factory():
    made = []

    def make(**kw):
        made.append(Bench(**kw))
        return made[-1]
    yield make
    for b in made:
        b.close()


def test_the_drives_are_booted_checked_configured_read_back_and_started(bench_factory):
    b = bench_factory()
    for axis in "XYZ":  # as a drive powers up: pre-operational, no heartbeat configured yet
        b.sim.nmt[axis] = PRE_OPERATIONAL
    lines = []
    ids = start_drives(b.port, Config(), lines.append)
    assert set(ids) == {1, 2, 3}
    assert all(i.vendor == 0x0043524E and i.product == 0x402 for i in ids.values())
    assert [ln.split(":")[1].strip() for ln in lines] == ["drive X (node 1)", "drive Y (node 2)", "drive Z (node 3)"]
    assert b.sim.nmt == {a: OPERATIONAL for a in "XYZ"}
    for axis in plan.DRIVE_NODES:
        sdo = b.sim.sdo[axis]
        assert sdo.configured() == []
        assert sdo.value(plan.MODES_OF_OPERATION) == plan.MODE_CYCLIC_SYNC_VELOCITY
        assert sdo.value(plan.ABORT_CONNECTION_OPTION) == plan.DRIVE_ABORT_OPTION
        assert sdo.value(0x1016, 1) == plan.FIRMWARE_NODE << 16 | plan.DRIVE_CONSUMER_MS
        assert sdo.value(0x1017) == plan.DRIVE_HEARTBEAT_MS
    # the order a master keeps: reset communication, boot-up, SDO, and NMT start last
    assert b.seen.index("NMT") < b.seen.index("DRIVE_X_SDO_RX") and b.seen[-1] == "NMT"
    assert "SYNC" not in b.seen  # nothing cyclic before the loop


def test_profile_velocity_from_the_site_configuration(bench_factory):
    b = bench_factory()
    start_drives(b.port, from_dict({"drives": {"mode": "profile_velocity"}}), lambda _: None)
    assert all(b.sim.sdo[a].value(plan.MODES_OF_OPERATION) == plan.MODE_PROFILE_VELOCITY for a in "XYZ")


def test_the_drives_consumer_time_of_the_firmwares_heartbeat_is_the_sites(bench_factory):
    b = bench_factory()
    start_drives(b.port, from_dict({"drives": {"drive_consumer_s": 0.2}}), lambda _: None)
    assert all(b.sim.sdo[a].value(0x1016, 1) == plan.FIRMWARE_NODE << 16 | 200 for a in "XYZ")
    assert all(b.sim._consumer_cycles(a) == round(0.2 / 0.002) for a in "XYZ")


def test_the_drives_quick_stop_is_the_sites_in_each_drives_counts(bench_factory):
    """0x6085 from [drives] quick_stop_deceleration_mps2 by each axis's counts per metre;
    the simulator's drive then stops at it (its quick stop, on a communication loss)."""
    b = bench_factory()
    cfg = from_dict({"drives": {"quick_stop_deceleration_mps2": 3.0, "counts_per_m_z": 40_000.0}})
    start_drives(b.port, cfg, lambda _: None)
    assert [b.sim.sdo[a].value(plan.QUICK_STOP_DECELERATION) for a in "XYZ"] == [300_000, 300_000, 120_000]
    assert b.sim.drives["X"].quick_stop == pytest.approx(3.0)
    with pytest.raises(ConfigError, match="drives.quick_stop_deceleration_mps2 = 1.0: must not be below "
                                          "safety.stop_deceleration_mps2 = 1.5"):
        from_dict({"drives": {"quick_stop_deceleration_mps2": 1.0}})


def test_a_drive_that_never_boots_is_named(bench_factory):
    b = bench_factory(deaf="Y")
    with pytest.raises(BootTimeout, match=r"drive Y \(node 2\): no boot-up within 0.3 s"):
        start_drives(b.port, from_dict({"drives": {"boot_timeout_s": 0.3}}), lambda _: None)


def test_a_drive_that_is_not_the_edss_is_refused_in_one_error(bench_factory):
    b = bench_factory()
    b.sim.sdo["Z"].stored[(0x1018, 2)] = 0x999
    b.sim.sdo["Z"].reset(communication_only=False)
    with pytest.raises(IdentityMismatch, match=r"drive Z \(node 3\): identity vendor 0x0043524E product "
                                               r"0x00000999, the EDS .* describes .* product 0x00000402"):
        start_drives(b.port, Config(), lambda _: None)
    assert b.sim.nmt["Z"] != OPERATIONAL


def test_an_sdo_abort_is_said_in_words_with_its_object(bench_factory):
    b = bench_factory()
    server = b.sim.sdo["Y"]
    write = server._write

    def no_csv(index, subindex, var, raw):  # a drive without cyclic synchronous velocity
        if index == plan.MODES_OF_OPERATION and raw == plan.MODE_CYCLIC_SYNC_VELOCITY:
            raise _Abort(VALUE_RANGE)
        write(index, subindex, var, raw)
    server._write = no_csv
    with pytest.raises(ConfigurationError, match=r"drive Y \(node 2\).*0x6060.*SDO abort 0x06090030: "
                                                 r"Value range of parameter exceeded"):
        start_drives(b.port, Config(), lambda _: None)


def test_the_drives_refuse_a_mapping_they_cannot_send(bench_factory):
    """The simulator's drives have fixed PDO contents: a mapping of another object is
    refused (SDO abort 0x06040041), as a drive with fixed mappings refuses it."""
    b = bench_factory()
    server = b.sim.sdo["X"]
    disable = bytes([0x23, 0x00, 0x18, 0x01]) + (plan.tpdo1_id(1) | 1 << 31).to_bytes(4, "little")
    assert server.request(disable)[0] == 0x60
    other = bytes([0x23, 0x00, 0x1A, 0x01]) + (0x606C0020).to_bytes(4, "little")  # velocity actual
    answer = server.request(other)
    assert answer[0] == 0x80 and int.from_bytes(answer[4:], "little") == 0x06040041
    # and none at all while the PDO is valid
    enable = bytes([0x23, 0x00, 0x18, 0x01]) + plan.tpdo1_id(1).to_bytes(4, "little")
    assert server.request(enable)[0] == 0x60
    same = bytes([0x23, 0x00, 0x1A, 0x01]) + (0x60410010).to_bytes(4, "little")
    assert int.from_bytes(server.request(same)[4:], "little") == 0x06040043


@contextlib.contextmanager
def _recovery_on(bench, config):
    """DriveRecovery as the service runs it: a reader thread (the loop's part) hands it
    every frame the port receives; closed on the way out."""
    recovery = DriveRecovery(PortSender(bench.port), config)
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            msg = bench.port.recv(0.01)
            if msg is not None:
                recovery.notify(msg)
    reader = threading.Thread(target=loop, daemon=True)
    reader.start()
    try:
        yield recovery
    finally:
        stop.set()
        reader.join(1)
        recovery.close()


def _first_reports(recovery):
    """(reports, configured, failed) polled until the first report, for up to 3 s."""
    reports, done, failed = [], set(), set()
    for _ in range(300):
        texts, ok, bad = recovery.poll()
        reports += texts
        done |= ok
        failed |= bad
        if reports:
            break
        time.sleep(0.01)
    return reports, done, failed


def test_a_drive_that_reset_is_configured_again_by_the_background_worker(bench_factory):
    """DriveRecovery, as the service runs it: its own thread does the SDO transfers and the
    NMT start; the loop's part is to hand it the frames it receives (here a reader thread)
    and to read its reports without waiting."""
    b = bench_factory()
    b.sim.sdo["Y"].stored = {}  # a drive never commissioned: it comes back with the EDS's defaults
    b.sim.reboot("Y")
    sdo = b.sim.sdo["Y"]
    assert (sdo.value(0x1017), sdo.value(0x1016, 1), sdo.value(plan.MODES_OF_OPERATION)) == (0, 0, 0)
    assert b.sim.nmt["Y"] == PRE_OPERATIONAL
    with _recovery_on(b, Config()) as recovery:
        assert recovery.poll() == ([], frozenset(), frozenset())
        recovery.request(("Y",))
        reports, done, failed = _first_reports(recovery)
        assert not failed
        assert done == {"Y"}
        assert len(reports) == 1 and re.fullmatch(r"drive Y \(node 2\): vendor 0x0043524E, product 0x00000402, "
                                                  r"revision 0x00010000, serial \d+; configured again, NMT start sent",
                                                  reports[0]), reports
        assert sdo.configured() == [] and b.sim.nmt["Y"] == OPERATIONAL
        assert sdo.value(0x1017) == plan.DRIVE_HEARTBEAT_MS
        assert sdo.value(0x1016, 1) == plan.FIRMWARE_NODE << 16 | plan.DRIVE_CONSUMER_MS
        assert sdo.value(plan.MODES_OF_OPERATION) == plan.MODE_CYCLIC_SYNC_VELOCITY
        assert b.sim.nmt["X"] == b.sim.nmt["Z"] == OPERATIONAL
        assert not any(n.startswith(("DRIVE_X_SDO", "DRIVE_Z_SDO")) for n in b.seen)  # only the drive asked for


def test_a_drive_that_cannot_be_configured_again_is_reported_in_words(bench_factory):
    b = bench_factory()
    b.sim.sdo["Z"].stored[(0x1018, 2)] = 0x999  # another product than the EDS's, after its reset
    b.sim.reboot("Z")
    with _recovery_on(b, from_dict({"drives": {"sdo_timeout_s": 0.2}})) as recovery:
        recovery.request(("Z",))
        reports, done, failed = _first_reports(recovery)
        assert not done
        assert failed == {"Z"}
        assert len(reports) == 1 and reports[0].startswith("drive Z: configuring it again failed: drive Z (node 3): "
                                                           "identity vendor 0x0043524E product 0x00000999"), reports
        assert b.sim.nmt["Z"] != OPERATIONAL
