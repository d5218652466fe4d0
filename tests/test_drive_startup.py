"""The service's start-up as the drives' NMT master (firmware/drive_startup.py) against
the simulator's drives (CiA 402 slaves on the canopen library from the shipped EDS,
hil_sim/canopen_drive.py),
in one process on python-can's virtual bus: the full start-up with its read-back, and
each way it can fail with one clear error."""
import contextlib
import re
import threading
import time

import can
import pytest
from canopen.sdo import SdoAbortedError

from drivers import canopen_plan as plan
from drivers.bus import BusConfig, open_bus
from drivers.canopen_master import BootTimeout, ConfigurationError, IdentityMismatch
from firmware.config import Config, ConfigError, from_dict
from firmware.drive_startup import DriveRecovery, PortSender, start_drives
from hil_sim import scenario
from hil_sim.canopen_drive import MAPPING_NOW, NOT_MAPPABLE, VALUE_RANGE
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
        for axis in self.deaf:
            self.sim.nodes[axis].power_off()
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
    b.sim.advance()  # (a drive takes its new ramps at its next period)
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
    b.sim.reboot("Z")
    with pytest.raises(IdentityMismatch, match=r"drive Z \(node 3\): identity vendor 0x0043524E product "
                                               r"0x00000999, the EDS .* describes .* product 0x00000402"):
        start_drives(b.port, Config(), lambda _: None)
    assert b.sim.nmt["Z"] != OPERATIONAL


def test_an_sdo_abort_is_said_in_words_with_its_object(bench_factory):
    b = bench_factory()

    def no_csv(index, subindex, od, data):  # a drive without cyclic synchronous velocity
        if index == plan.MODES_OF_OPERATION and data[0] == plan.MODE_CYCLIC_SYNC_VELOCITY:
            raise SdoAbortedError(VALUE_RANGE)
    b.sim.nodes["Y"].node.add_write_callback(no_csv)
    with pytest.raises(ConfigurationError, match=r"drive Y \(node 2\).*0x6060.*SDO abort 0x06090030: "
                                                 r"Value range of parameter exceeded"):
        start_drives(b.port, Config(), lambda _: None)


def _sdo_write(sim, node, index, subindex, value, size=4):
    """One expedited SDO download to a simulated drive: (answer's command byte, abort code)."""
    request = bytes([0x23 | (4 - size) << 2, index & 0xFF, index >> 8, subindex]) + value.to_bytes(4, "little")
    rx, tx = plan.sdo_ids(node)
    answers = [m for m in sim.on_frame(can.Message(arbitration_id=rx, data=request, is_extended_id=False))
               if m.arbitration_id == tx]
    assert len(answers) == 1
    return answers[0].data[0], int.from_bytes(answers[0].data[4:8], "little")


def test_the_mapping_the_master_writes_is_the_mapping_the_drive_sends():
    """A drive's TPDO1 remapped by SDO (velocity actual, then the status word) is sent so
    from the next SYNC on; a mapping while the PDO is valid, or of an object that cannot
    be mapped, is refused with its CiA 301 abort."""
    sim = Simulator(scenario.from_dict({}))
    cob = plan.tpdo1_id(1)
    assert _sdo_write(sim, 1, 0x1A00, 1, 0x606C0020) == (0x80, MAPPING_NOW)  # the PDO is valid
    assert _sdo_write(sim, 1, 0x1800, 1, cob | 1 << 31) == (0x60, 0)       # disabled
    assert _sdo_write(sim, 1, 0x1A00, 0, 0, size=1) == (0x60, 0)
    assert _sdo_write(sim, 1, 0x1A00, 1, 0x10180120) == (0x60, 0)  # an entry is taken while the count is 0...
    assert _sdo_write(sim, 1, 0x1A00, 0, 1, size=1) == (0x80, NOT_MAPPABLE)  # ...the identity is not mappable
    assert _sdo_write(sim, 1, 0x1A00, 1, 0x606C0020) == (0x60, 0)  # velocity actual
    assert _sdo_write(sim, 1, 0x1A00, 2, 0x60410010) == (0x60, 0)  # status word
    assert _sdo_write(sim, 1, 0x1A00, 0, 2, size=1) == (0x60, 0)
    disabled = [m for m in sim.period() if m.arbitration_id == cob]
    assert disabled == []  # not sent while disabled
    assert _sdo_write(sim, 1, 0x1800, 1, cob) == (0x60, 0)
    sim.plant.s.vcx = 0.2  # the cart moving: a velocity the drive reports
    for _ in range(3):
        sent = [m for m in sim.period() if m.arbitration_id == cob]
    node = sim.nodes["X"]
    assert len(sent) == 1 and len(sent[0].data) == 6
    assert int.from_bytes(sent[0].data[:4], "little", signed=True) == node.value(plan.VELOCITY_ACTUAL) != 0
    assert int.from_bytes(sent[0].data[4:6], "little") == node.value(plan.STATUS_WORD)
    assert node.configured() == ["0x1A00: 0x606C0020, 0x60410010"]  # not the plan's any more
    # CiA 301: a valid PDO's COB-ID is not changed (disable it first), types 241-251 are reserved
    assert _sdo_write(sim, 1, 0x1800, 1, plan.tpdo1_id(1) + 4) == (0x80, VALUE_RANGE)
    assert _sdo_write(sim, 1, 0x1800, 2, 245, size=1) == (0x80, VALUE_RANGE)
    assert _sdo_write(sim, 1, 0x1800, 1, plan.tpdo1_id(1)) == (0x60, 0)  # the same COB-ID again: fine
    others = [m for m in sim.period() if m.arbitration_id == plan.tpdo1_id(2)]
    assert len(others) == 1 and len(others[0].data) == 6  # drive Y: status word + position, as planned
    assert int.from_bytes(others[0].data[:2], "little") == sim.nodes["Y"].value(plan.STATUS_WORD)


@contextlib.contextmanager
def _recovery_on(bench, config, identities=None):
    """DriveRecovery as the service runs it: a reader thread (the loop's part) hands it
    every frame the port receives; closed on the way out."""
    recovery = DriveRecovery(PortSender(bench.port), config, identities=identities)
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


def test_a_drive_swapped_while_the_crane_was_up_is_not_configured_again(bench_factory):
    """Another serial after the reset than at start-up (a drive replaced, the crane left
    powered): its position cannot carry over, so the worker refuses it in words and leaves
    it pre-operational; the same drive is configured again."""
    b = bench_factory()
    identities = start_drives(b.port, Config(), lambda _: None)
    b.sim.nodes["Y"].serial += 1  # the replacement
    b.sim.reboot("Y")
    b.sim.reboot("Z")  # the same drive, reset
    with _recovery_on(b, Config(), identities) as recovery:
        recovery.request(("Y", "Z"))
        reports, done, failed = [], set(), set()
        for _ in range(300):
            texts, ok, bad = recovery.poll()
            reports, done, failed = reports + texts, done | ok, failed | bad
            if len(reports) == 2:
                break
            time.sleep(0.01)
    assert failed == {"Y"} and done == {"Z"}, reports
    assert re.fullmatch(r"drive Y: configuring it again failed: drive Y \(node 2\): vendor .*serial \d+ now, "
                        r"vendor .*serial \d+ at start-up: another drive; its position does not carry over "
                        r"\(restart the service: start-up homes it\)", reports[0]), reports
    assert b.sim.nmt["Y"] == PRE_OPERATIONAL and b.sim.nmt["Z"] == OPERATIONAL

