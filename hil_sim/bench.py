"""The HIL bench: firmware and simulator as two processes on one bus.

It sits above both programs (it starts and watches them), so it lives here,
in the simulator's package: the firmware never imports the simulator.

    python -m hil_sim.bench [--scenario demo] [--out build/run] [--bus auto|vcan0|netns|virtual]

What ``make run`` does: picks the best bus the machine has (vcan0 if present,
else udp_multicast in a private loopback-only namespace when root, else
python-can's virtual bus with both in one process on two threads, saying
so), commissions the crane first as a site would (crane-calibrate's measurement
on the simulated sensors, into the firmware's configuration; --uncalibrated
leaves it out), runs the scenario in real time with a live one-line status,
ends with a summary and writes a PNG plot. The tests and benchmarks use ``run_pair``.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from drivers import netns
from drivers.bus import UDP_MULTICAST_GROUP, BusConfig, open_bus
from drivers.cli import ArgumentParser
from drivers.dbc import PERIOD_S
from drivers.tracelog import TraceWriter
from firmware import config as cfgmod
from firmware import service
from firmware.calibrate_cli import rounded, updated_toml
from firmware.service import FirmwareLoop, LoopHooks, SignalsCsv
from firmware.units import DEG

from . import scenario as scmod
from .commissioning import run_calibration
from .runner import FIRST_SYNC, SCRIPT_LATE, TruthWriter
from .runner import run as sim_run
from .sim import Simulator

PY = sys.executable


@dataclass
class PairResult:
    bus: str
    workdir: Path
    firmware_rc: int | None
    sim_rc: int | None
    firmware_out: str
    sim_out: str
    stats: dict = field(default_factory=dict)

    def truth(self) -> list[dict]:
        with open(self.workdir / "truth.csv", newline="") as fh:
            return [{k: _num(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def _num(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def _script_late_s(sim_out: str) -> float:
    """How late the simulator's script runs (its last SCRIPT_LATE line; 0 before any)."""
    i = sim_out.rfind(SCRIPT_LATE)
    if i < 0:
        return 0.0
    try:
        return float(sim_out[i + len(SCRIPT_LATE):].split()[0])
    except (IndexError, ValueError):
        return 0.0


def run_pair(scenario: str, workdir: Path, interface: str, channel: str, *, clock: str = "realtime",
             duration_s: float | None = None, config: str | None = None, prefix: list[str] | None = None,
             kill_firmware_after_s: float | None = None, kill_sim_after_s: float | None = None,
             sim_dies: bool = False,
             status_line: bool = False, extra_firmware_s: float = 1.0, after_kill_s: float = 3.0,
             timeout_s: float = 600, sim_priority: int = 0, startup_allowance_s: float = 0.0) -> PairResult:
    """Simulator and firmware as two processes; ``prefix`` runs both inside a namespace.
    ``sim_priority``: the simulator under SCHED_FIFO at this priority (as deployed, the
    firmware's own comes from its configuration). ``startup_allowance_s``: both run this
    much longer than the scenario says, so that a script the operator's wait for the ready
    lamp delayed (a start-up slowed by a loaded machine, ``when_ready``) still fits."""
    workdir.mkdir(parents=True, exist_ok=True)
    prefix = prefix or []
    bus = ["--interface", interface, "--channel", channel]
    sim_cmd = prefix + [PY, "-m", "hil_sim", "--scenario", scenario, *bus, "--clock", clock,
                        "--truth", str(workdir / "truth.csv"), "--frames", str(workdir / "frames.log"),
                        "--idle-timeout", "2"]
    if sim_priority:
        sim_cmd += ["--realtime-priority", str(sim_priority)]
    if startup_allowance_s:
        duration_s = (duration_s or scmod.load(scenario).run.duration_s) + startup_allowance_s
    if duration_s:
        sim_cmd += ["--duration", str(duration_s)]
    fw_cmd = prefix + [PY, "-m", "firmware", *bus, "--signals", str(workdir / "signals.csv"),
                       "--stats-json", str(workdir / "stats.json")]
    if kill_sim_after_s is None and not sim_dies:
        # the firmware ends (with its controlled stop) just before the simulator does,
        # so the end of a run is not a pile of sensor timeouts
        sim_duration = duration_s or scmod.load(scenario).run.duration_s
        fw_cmd += ["--duration", f"{max(0.1, sim_duration - 0.3):.3f}"]
    if clock == "lockstep":
        fw_cmd.append("--lockstep")
    if config:
        fw_cmd += ["--config", config]
    if status_line:
        fw_cmd.append("--status-line")
    sim_out = open(workdir / "sim.out", "w")
    fw_out = open(workdir / "firmware.out", "w")
    sim = subprocess.Popen(sim_cmd, stdout=sim_out, stderr=subprocess.STDOUT)
    time.sleep(0.5)  # let the simulator open its bus before the first SYNC
    fw = subprocess.Popen(fw_cmd, stdout=fw_out, stderr=None if status_line else subprocess.STDOUT)
    # kill times count from the simulator's first SYNC, the scenario's t = 0 (start-up may
    # take seconds where system calls are slow, as under user-mode Linux, or under load)
    start = None
    died_at = None
    launched = time.monotonic()
    try:
        while True:
            if start is None:
                if fw.poll() is not None:
                    break  # the firmware ended before its first SYNC: its start-up failed
                if FIRST_SYNC in (workdir / "sim.out").read_text() or time.monotonic() - launched > 60:
                    start = time.monotonic()
                else:
                    time.sleep(0.02)
                    continue
            elapsed = time.monotonic() - start
            if kill_firmware_after_s is not None or kill_sim_after_s is not None:
                # (kill times are the script's: as late as the operator's wait made it)
                elapsed -= _script_late_s((workdir / "sim.out").read_text())
            if kill_firmware_after_s is not None and elapsed > kill_firmware_after_s and fw.poll() is None:
                fw.kill()  # SIGKILL: no controlled stop, the drives' watchdogs must act
            if kill_sim_after_s is not None and elapsed > kill_sim_after_s and sim.poll() is None:
                sim.kill()
            if sim.poll() is not None:
                if sim_dies and died_at is None:
                    died_at = elapsed
                if kill_sim_after_s is not None or sim_dies:
                    if elapsed > (died_at if sim_dies else kill_sim_after_s) + after_kill_s:
                        break
                else:
                    break
            if elapsed > timeout_s:
                break
            time.sleep(0.05)
        if fw.poll() is None:
            time.sleep(extra_firmware_s if kill_sim_after_s is None and not sim_dies else 0.0)
            fw.send_signal(signal.SIGTERM)
            try:
                fw.wait(timeout=15)
            except subprocess.TimeoutExpired:
                fw.kill()
    finally:
        for p in (sim, fw):
            if p.poll() is None:
                p.kill()
                p.wait()
        sim_out.close()
        fw_out.close()
    stats_path = workdir / "stats.json"
    return PairResult(f"{interface}:{channel}", workdir, fw.returncode, sim.returncode,
                      (workdir / "firmware.out").read_text(), (workdir / "sim.out").read_text(),
                      json.loads(stats_path.read_text()) if stats_path.exists() else {})


def run_pair_on(how: str, scenario: str, workdir: Path, namespace: str = "crane-run", **options) -> PairResult:
    """run_pair on the bus ``netns.best_bus`` chose: vcan0, or udp_multicast in a private
    loopback-only namespace (never outside one)."""
    if how == "vcan0":
        return run_pair(scenario, workdir, "socketcan", "vcan0", **options)
    if how == "netns":
        with netns.namespace(namespace) as ns:
            return run_pair(scenario, workdir, "udp_multicast", UDP_MULTICAST_GROUP,
                            prefix=netns.exec_argv(ns, []), **options)
    raise ValueError(f"two processes on one bus need vcan0 or a namespace, not {how!r}")


def run_threads_virtual(scenario_name: str, workdir: Path, status_line: bool, config: str | None = None) -> PairResult:
    """No kernel bus and no root: both programs in this process, two threads."""
    workdir.mkdir(parents=True, exist_ok=True)
    cfg_bus = BusConfig("virtual", "crane-bench")
    sc = scmod.load(scenario_name)
    sim = Simulator(sc)
    sim_port, fw_port = open_bus(cfg_bus), open_bus(cfg_bus)
    truth = TruthWriter(str(workdir / "truth.csv"))
    frames = TraceWriter(workdir / "frames.log")
    done = []
    t = threading.Thread(target=lambda: done.append(sim_run(sim, sim_port, "realtime", sc.run.duration_s,
                                                            truth, frames, 10.0, lambda: False)))
    t.start()
    sig_file = SignalsCsv(workdir / "signals.csv")

    def on_cycle(cycle, out):
        sig_file.write(cycle, out)
        if status_line and cycle % 50 == 0:
            sys.stderr.write(service.status_line(cycle, out))

    loop = FirmwareLoop(fw_port, cfgmod.load(config), hooks=LoopHooks(on_cycle=on_cycle, should_stop=lambda: bool(done)))
    result = loop.run()
    t.join()
    for x in (truth, frames, sim_port, fw_port, sig_file):
        x.close()
    return PairResult("virtual:crane-bench (one process)", workdir, 0, 0, "", done[0] if done else "",
                      result.stats.summary())


def summarise(result: PairResult) -> list[str]:
    truth = result.truth()
    deg = 1 / DEG
    lines = [f"bus: {result.bus}"]
    if truth:
        lines.append(f"simulated {truth[-1]['t_s']:.1f} s: max cable angle "
                     f"{max(abs(r['theta1_rad']) for r in truth) * deg:.2f} deg, max bridge speed "
                     f"{max(abs(r['vx_mps']) for r in truth):.2f} m/s, payload lifted "
                     f"{max(r['pz_m'] for r in truth) - truth[0]['pz_m']:.3f} m, final angle "
                     f"{abs(truth[-1]['theta1_rad']) * deg:.3f} deg")
    s = result.stats
    if s:
        lines.append(f"loop: {s.get('cycles')} cycles, {s.get('missed_cycles')} missed, "
                     f"jitter p99 {s.get('jitter_p99_us')} us, latency p99 {s.get('latency_p99_us')} us")
    for line in result.firmware_out.splitlines():
        if "fault" in line or "mode:" in line:
            lines.append(line)
    return lines


#: The firmware's timing limits on the bench, as in the HIL tests (tests/data/hil_firmware.toml,
#: where each is argued): a shared two-core virtual machine takes the CPU from both programs at
#: times. Measured here with the product's limits (make run, session 39): the loop overran in
#: streaks of up to 35 periods when the host was busy, the simulator's answers then came after the
#: collection window and the sources timed out. The product's limits are
#: for a crane PC; make bench-realtime measures the loop against them.
BENCH_TIMING = """[safety]
overrun_limit = 100
late_wakeup_limit_s = 0.15
pendant_timeout_cycles = 150
sensor_timeout_cycles = 100

[drives]
drive_consumer_s = 0.2
"""


def _as_deployed(out: Path) -> dict:
    """As root, both programs run as on a crane PC: the firmware under SCHED_FIFO 80 with
    locked memory (what the systemd unit grants), the simulator one priority below; a
    shared machine's scheduling stalls otherwise stop the demo under control. Root or not,
    the timing limits are the bench's (BENCH_TIMING), said on the console."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = out / "firmware.toml"
    text = "# the bench: the product's configuration, run as deployed\n"
    if os.geteuid() == 0:
        text += "[service]\nrealtime_priority = 80\nlock_memory = true\n\n"
    text += "# the bench's timing limits (hil_sim.bench.BENCH_TIMING): this machine is shared\n" + BENCH_TIMING
    cfg.write_text(text)
    _say_timing(cfgmod.load(str(cfg)).safety, cfgmod.Config().safety)
    deployed = {"config": str(cfg)}
    if os.geteuid() == 0:
        deployed["sim_priority"] = 79
    return deployed


def _say_timing(bench, product) -> None:
    """The bench's timing limits against the product's, on the console (both from the
    configurations themselves: nothing restated by hand)."""
    def ms(periods: int) -> str:
        return f"{periods * PERIOD_S * 1e3:g} ms"
    print(f"bench: the HIL tests' timing limits (a shared machine; a crane PC keeps the product's): "
          f"a fault after {bench.overrun_limit} loop overruns in a row (product {product.overrun_limit}), "
          f"a source silent {ms(bench.sensor_timeout_cycles)} ({ms(product.sensor_timeout_cycles)}), "
          f"a late wake-up of {bench.late_wakeup_limit_s * 1e3:g} ms ({product.late_wakeup_limit_s * 1e3:g} ms)",
          flush=True)


def _commissioned(out: Path, scenario_name: str, deployed: dict) -> dict:
    """As on a site, the crane commissioned before the firmware starts: crane-calibrate's
    measurement, on the scenario's sensors in the simulator, written into the firmware's
    configuration (the bench's own, or a new one beside the run)."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = Path(deployed.get("config") or out / "firmware.toml")
    text = cfg.read_text() if "config" in deployed else "# the bench: the product's configuration, commissioned\n"
    sc = scmod.load(scenario_name)
    result = run_calibration(sc, sc.run.seed)
    if not result.ok:
        raise RuntimeError("commissioning in the simulator failed: " + "; ".join(result.problems))
    for line in result.table():
        print(f"bench: commissioning: {line}")
    cfg.write_text(updated_toml(text, rounded(result.overrides()), "crane-calibrate, in the simulator"))
    return {**deployed, "config": str(cfg)}


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m hil_sim.bench", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="demo")
    parser.add_argument("--out", default="build/run")
    parser.add_argument("--bus", choices=("auto", "vcan0", "netns", "virtual"), default="auto")
    parser.add_argument("--uncalibrated", action="store_true",
                        help="no commissioning first: the shipped Hall calibration (offset 0, gain 1)")
    args = parser.parse_args(argv)
    try:
        scmod.load(args.scenario)
    except scmod.ConfigError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"bench: --out {out}: not a directory", file=sys.stderr)
        return 2
    how, why = netns.best_bus() if args.bus == "auto" else (args.bus, args.bus)
    print(f"bench: {why}", flush=True)
    deployed = _as_deployed(out)
    if not args.uncalibrated:
        deployed = _commissioned(out, args.scenario, deployed)
    if how == "virtual":
        result = run_threads_virtual(args.scenario, out, status_line=True, config=deployed.get("config"))
    else:
        result = run_pair_on(how, args.scenario, out, status_line=True, **deployed)
    sys.stderr.write("\n")
    for line in summarise(result):
        print(line)
    from .plot import plot_run  # matplotlib: the [plot] extra
    png = out / f"{Path(args.scenario).stem}.png"
    plot_run(out / "truth.csv", out / "signals.csv", png, f"{args.scenario} over {result.bus}")
    print(f"plot: {png}")
    return 0 if result.firmware_rc in (0, None) else 1


if __name__ == "__main__":
    sys.exit(main())
