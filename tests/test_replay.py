"""The trace replay tool: golden regression, formats, bad input, inspect, play,
and the black box."""
import gzip
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from drivers.bus import BusConfig, open_bus
from drivers.tracelog import BlackBox, TraceWriter, read_trace
from firmware import replay

GOLDEN = Path(__file__).resolve().parent / "data" / "golden"
TRACE = GOLDEN / "hil_coop.log.gz"


def crane_replay(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "firmware.replay", *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def _same_row(a: str, b: str) -> bool:
    for x, y in zip(a.split(","), b.split(","), strict=True):
        if x == y:
            continue
        try:
            fx, fy = float(x), float(y)
        except ValueError:
            return False
        # one unit in the ninth significant digit, where the printing rounds
        unit = 10.0 ** (math.floor(math.log10(max(abs(fx), abs(fy)))) - 8)
        if not abs(fx - fy) <= 1.01 * unit:
            return False
    return True


def test_golden_trace_replays_exactly(tmp_path):
    signals = tmp_path / "signals.csv"
    out_trace = tmp_path / "commands.log"
    proc = crane_replay("offline", TRACE, "--config", GOLDEN / "site.toml", "--tolerance", "0", "--signals", signals,
                        "--out-trace", out_trace)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "matches the recording" in proc.stdout
    assert "another configuration" not in proc.stdout
    golden = gzip.open(GOLDEN / "hil_coop.signals.csv.gz", "rt").read().splitlines()
    mine = signals.read_text().splitlines()
    assert len(mine) == len(golden) > 2000
    assert mine[0] == golden[0]
    # the commands above match the recording bit for bit on the wire; the internal
    # signals, printed to 9 digits, match to rounding: the cycle's scalar Kalman filter
    # agrees with filterpy's matrices to 1e-15, which can flip a ninth digit
    diff = next((i for i, (a, b) in enumerate(zip(mine, golden)) if not _same_row(a, b)), None)
    assert diff is None, f"signals differ from the golden ones at line {diff}: regenerate on purpose " \
                         f"(tests/data/golden/make_golden.py) if the change is meant"
    commands = read_trace(out_trace)
    assert sum(1 for m in commands if m.arbitration_id == 0x201) == len(mine) - 1


def test_a_changed_gain_makes_the_comparison_fail_and_says_why(tmp_path):
    cfg = tmp_path / "other.toml"
    cfg.write_text("[horizontal]\nzeta = 0.5\n")
    proc = crane_replay("offline", TRACE, "--config", cfg)
    assert proc.returncode == 1
    assert "DIVERGES from cycle" in proc.stdout
    assert "recorded with another configuration" in proc.stdout and "horizontal.zeta 0.9 -> 0.5" in proc.stdout


def _excerpt(tmp_path, suffix, cycles=400):
    frames = read_trace(TRACE)
    syncs = [i for i, m in enumerate(frames) if m.arbitration_id == 0x80]
    part = frames[: syncs[cycles]]
    path = tmp_path / f"excerpt{suffix}"
    with TraceWriter(path) as w:
        for m in part:
            w.write(m)
    (tmp_path / "excerpt.meta.json").write_bytes((GOLDEN / "hil_coop.meta.json").read_bytes())
    return path


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc", ".csv", ".asc.gz"])
def test_every_format_python_can_writes(tmp_path, suffix):
    path = _excerpt(tmp_path, suffix)
    proc = crane_replay("offline", path, "--config", GOLDEN / "site.toml", "--tolerance", "0")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "399 compared" in proc.stdout or "400 compared" in proc.stdout


def test_unknown_identifiers_are_reported_not_fatal(tmp_path):
    frames = read_trace(TRACE)[:6000]
    path = tmp_path / "with_unknown.log"
    with TraceWriter(path) as w:
        for i, m in enumerate(frames):
            w.write(m)
            if i % 500 == 0:
                w.write(can.Message(timestamp=m.timestamp, arbitration_id=0x7AB, data=b"\x01\x02",
                                    is_extended_id=False))
    proc = crane_replay("offline", path, "--config", GOLDEN / "site.toml", "--tolerance", "0")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "unknown identifiers (ignored): 0x7AB x12" in proc.stdout
    assert "cannot tell which configuration" in proc.stdout  # no meta beside this one


@pytest.mark.parametrize("case", ["empty", "garbage", "truncated_blf", "truncated_gz", "unknown_suffix",
                                  "missing", "no_sync"])
def test_bad_input_is_one_clear_line(tmp_path, case):
    if case == "empty":
        path = tmp_path / "empty.log"
        path.write_text("")
    elif case == "garbage":
        path = tmp_path / "garbage.asc"
        path.write_bytes(bytes(range(256)) * 20)
    elif case == "truncated_blf":
        full = _excerpt(tmp_path, ".blf")
        path = tmp_path / "cut.blf"
        path.write_bytes(full.read_bytes()[: full.stat().st_size // 3])
    elif case == "truncated_gz":
        path = tmp_path / "cut.log.gz"
        path.write_bytes(TRACE.read_bytes()[:5000])
    elif case == "unknown_suffix":
        path = tmp_path / "trace.txt"
        path.write_text("hello")
    elif case == "missing":
        path = tmp_path / "nothing.log"
    else:
        path = tmp_path / "nosync.log"
        with TraceWriter(path) as w:
            w.write(can.Message(timestamp=1.0, arbitration_id=0x192, data=bytes(4), is_extended_id=False))
    for cmd in ("offline", "inspect"):
        proc = crane_replay(cmd, path)
        if case == "no_sync" and cmd == "inspect":
            assert proc.returncode == 0
            continue
        assert proc.returncode == 2, (cmd, proc.stdout, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("crane-replay: "), proc.stderr
        assert "Traceback" not in proc.stderr


def test_inspect_summarises_and_finds_the_errors(tmp_path):
    frames = read_trace(TRACE)[:3000]
    path = tmp_path / "damaged.log"
    with TraceWriter(path) as w:
        for i, m in enumerate(frames):
            if m.arbitration_id == 0x192 and i in range(1000, 1100):
                continue  # some load cell frames lost
            if m.arbitration_id == 0x190 and 1500 < i < 1520:
                m = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id,
                                data=bytes([m.data[0] ^ 0xFF]) + bytes(m.data[1:]), is_extended_id=False)
            w.write(m)
    lines = []
    stats = replay.inspect(str(path), decode=False, out=lines.append)
    by_name = {r["name"]: r for r in stats["ids"]}
    assert by_name["LOAD_CELL"]["counter_jumps"] >= 1
    assert stats["crc_errors"] >= 1 and by_name["CABLE_ANGLE"]["bad"] >= 1
    assert by_name["SYNC"]["rate_hz"] == pytest.approx(500, rel=0.1)
    assert 40 < stats["bus_load_pct"] < 75
    assert any(line.startswith("bus load:") for line in lines)
    decoded = []
    replay.inspect(str(path), decode=True, out=decoded.append)
    assert any("CableAngle(" in line for line in decoded) and any("BAD crc" in line for line in decoded)


def test_play_puts_the_trace_on_a_bus_with_filters_speed_and_loops():
    frames = read_trace(TRACE)[:1200]
    with_path = GOLDEN / "hil_coop.log.gz"
    cfg = BusConfig("virtual", "replay-play-test")
    got = []
    with open_bus(cfg) as tx, open_bus(cfg) as rx:
        def listen():
            while (m := rx.recv(1.0)) is not None:
                got.append(m)
        t = threading.Thread(target=listen)
        t.start()
        # only the cable angle and SYNC, at 4x speed, twice
        import firmware.replay as r
        orig = r.read_trace
        r.read_trace = lambda _: frames
        try:
            t0 = time.monotonic()
            res = replay.play(str(with_path), tx, speed=4.0, gap_s=0.0, skip_s=None,
                              ids={0x190, 0x080}, exclude=set(), loops=2)
            took = time.monotonic() - t0
        finally:
            r.read_trace = orig
        t.join()
    want = [m for m in frames if m.arbitration_id in (0x190, 0x080)]
    assert res["sent"] == 2 * len(want) == len(got)
    assert [m.data for m in got[: len(want)]] == [m.data for m in want]
    # the schedule is kept: at 4x the trace's span, twice, neither faster nor much slower;
    # the typical frame goes within 2 ms of its time even on a loaded machine (the tail
    # is the machine's: bench-replay reports it)
    span = (want[-1].timestamp - want[0].timestamp) / 4.0
    assert 2 * span <= took < 2 * span + 1.0
    assert res["timing_p50_us"] < 2000


def test_black_box_rotates_within_its_bound(tmp_path):
    box = BlackBox(tmp_path / "bb.log", max_bytes=20_000, keep_files=3)
    for m in read_trace(TRACE)[:5000]:
        box.record(m, m.timestamp)
    box.close()
    files = box.files()
    assert len(files) == 3
    assert sum(f.stat().st_size for f in files) < 3 * 20_000 + 2_000
    newest = max(files, key=lambda f: f.stat().st_mtime)
    assert len(read_trace(newest)) > 100


def test_inspect_decodes_the_canopen_frames_by_name(tmp_path):
    """Heartbeats (boot-up too), EMCY, SDO and NMT are shown decoded, by their DBC names."""
    from drivers.codec import Codec, Packer
    from drivers.frames import Emcy, Heartbeat, Nmt, Sdo

    codec = Codec()
    packer = Packer(codec)
    path = tmp_path / "canopen.log"
    frames = [("NMT", Nmt(0x82, 2)), ("HB_DRIVE_Y", Heartbeat(0)), ("DRIVE_Y_SDO_RX", Sdo(0x40, 0x1018, 1, 0)),
              ("DRIVE_Y_SDO_TX", Sdo(0x43, 0x1018, 1, 0x43524E)), ("DRIVE_Y_EMCY", Emcy(0x8130, 0x11, 0)),
              ("HB_DRIVE_Y", Heartbeat(5))]
    with TraceWriter(path) as w:
        for k, (name, frame) in enumerate(frames):
            w.write(packer.pack(name, frame), 1.0 + k * 0.001)
    lines = []
    replay.inspect(str(path), True, out=lines.append)
    text = "\n".join(lines)
    for name, frame in frames:
        assert f"{name} {frame}" in text, (name, text)  # e.g. "HB_DRIVE_Y Heartbeat(nmt_state=0, toggle=0)"
    assert "unknown identifiers: none" in text


def test_the_background_masters_nmt_start_is_the_cycles_drives_configured_input():
    """A field trace of a drive configured again mid-run: the firmware's NMT start to a
    drive (sent by its background master, recorded by the black box) is what the service
    told the cycle, in the period after; the start-up's, before the first SYNC, is none."""
    import can

    from drivers.codec import Codec, Packer
    from drivers.frames import DrivePdoCommand, Sync
    from firmware.replay import split_cycles
    codec = Codec()
    packer = Packer(codec)
    nmt_start = lambda node: can.Message(arbitration_id=0, data=bytes([1, node]), is_extended_id=False)
    frames = [nmt_start(0)]
    for k in range(3):
        frames.append(packer.pack("SYNC", Sync(k + 1)))
        frames += [packer.pack(n, DrivePdoCommand(0x06, 0)) for n in ("DRIVE_X_CMD", "DRIVE_Y_CMD", "DRIVE_Z_CMD")]
        if k == 1:
            frames += [nmt_start(2), nmt_start(0x55)]  # drive Y; a node that is no drive
    cycles, _, _ = split_cycles(frames, codec)
    assert [c.configured for c in cycles] == [frozenset(), frozenset({"Y"}), frozenset()]
