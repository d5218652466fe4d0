"""Benchmark: the replay tool (make bench-replay).

Makes a 62 s trace of a lockstep run (firmware cycle and simulator in process,
every frame through the codec, recorded as the black box would: SYNC, the
nodes' answers, the commands, the status), replays it offline through the
firmware's cycle (reading the file included) and reports cycles per second and
the factor over real time; then plays 5 s of it onto python-can's virtual bus
and reports the error of the send times against the trace's timestamps.
"""
import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import write_result  # noqa: E402

from drivers.bus import BusConfig, open_bus  # noqa: E402
from drivers.dbc import PERIOD_S  # noqa: E402
from drivers.frames import DRIVE_COMMANDS, Sync  # noqa: E402
from drivers.tracelog import TraceWriter, read_trace  # noqa: E402
from firmware import config as cfgmod  # noqa: E402
from firmware import replay  # noqa: E402
from firmware.blackbox import write_meta  # noqa: E402
from firmware.cycle import step  # noqa: E402
from firmware.inputs import inputs_from_receiver  # noqa: E402
from firmware.outputs import drive_pdos  # noqa: E402
from hil_sim import scenario  # noqa: E402
from hil_sim.lockstep import Lockstep  # noqa: E402

SCENARIO = Path(__file__).resolve().parent.parent / "data" / "scenarios" / "bench_realtime.toml"


def record(path: Path, seconds: float) -> int:
    ls = Lockstep(scenario.load(SCENARIO))
    packer, codec = ls.packer, ls.codec
    status = codec.specs["FW_STATUS"].schedule
    cycles = round(seconds / PERIOD_S)
    with TraceWriter(path) as w:
        for k in range(cycles):
            t = 1_800_000_000.0 + k * PERIOD_S
            w.write(packer.pack("SYNC", Sync(k % 240 + 1)), t)
            frames = ls.sim.period()
            for i, m in enumerate(frames):
                w.write(m, t + 0.0001 + i * 0.00002)
                ls.receiver.feed(m)
            inputs = inputs_from_receiver(ls.receiver, k)
            ls.receiver.tick()
            ls.state, out = step(ls.state, inputs, ls.config)
            for j, (name, c) in enumerate(zip(DRIVE_COMMANDS, drive_pdos(out.commands, ls.config.drives))):
                m = packer.pack(name, c)
                w.write(m, t + 0.0005 + j * 0.00002)
                ls.sim.on_frame(m)
            if status.due(k):
                w.write(packer.pack("FW_STATUS", out.status), t + 0.0006)
    write_meta(path, ls.config)
    return cycles


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="build/bench/replay.json")
    parser.add_argument("--trace", default="build/bench/replay-trace.log")
    parser.add_argument("--seconds", type=float, default=62.0, help="the recording's length")
    args = parser.parse_args(argv)
    trace = Path(args.trace)
    trace.parent.mkdir(parents=True, exist_ok=True)
    cycles = record(trace, args.seconds)
    cfg = cfgmod.load()
    t0 = time.perf_counter()
    cmp, _ = replay.offline(str(trace), cfg, None, None, 0.0, report=lambda *a: None)
    elapsed = time.perf_counter() - t0
    if cmp.diverged(0.0) or cmp.compared < cycles - 1:
        print(f"bench-replay: the replay does not match its own recording: {cmp.max_diff}", file=sys.stderr)
        return 1
    frames = read_trace(trace)
    five = [m for m in frames if m.timestamp < frames[0].timestamp + 5.0]
    part = trace.with_name("replay-play-5s.log")
    with TraceWriter(part) as w:
        for m in five:
            w.write(m)
    with open_bus(BusConfig("virtual", "bench-replay")) as port:
        play = replay.play(str(part), port, speed=1.0, gap_s=0.0, skip_s=None, ids=None, exclude=set(), loops=1)
    write_result({"trace_seconds": round(cycles * PERIOD_S, 1), "cycles": cmp.cycles,
                  "offline_seconds": round(elapsed, 3), "cycles_per_s": round(cmp.cycles / elapsed),
                  "realtime_factor": round(cmp.cycles * PERIOD_S / elapsed, 1),
                  "play_frames": play["sent"], "play_timing_p50_us": round(play["timing_p50_us"], 1),
                  "play_timing_p99_us": round(play["timing_p99_us"], 1),
                  "play_timing_max_us": round(play["timing_max_us"], 1)}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
