"""Soak: firmware and simulator for 10 minutes under SCHED_FIFO, as deployed
(make soak), writing build/bench/soak.json with the keys of realtime.json and the
host's steal time over the run (from /proc/stat): a stall the virtual machine
caused (its CPU given to another guest) is told apart from one of ours."""
import argparse
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_realtime import CONFIG, SCENARIO, result_keys  # noqa: E402
from benchlib import write_result  # noqa: E402

from drivers import netns  # noqa: E402
from hil_sim.bench import run_pair_on  # noqa: E402


def cpu_times() -> dict[str, int]:
    """The host's CPU time in jiffies, by kind (/proc/stat's first line)."""
    names = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    with open("/proc/stat") as fh:
        values = [int(v) for v in fh.readline().split()[1:9]]
    return dict(zip(names, values))


def soak_scenario(seconds: float, path: Path) -> Path:
    """The benchmark's minute of pushes and lifts, over and over for ``seconds``."""
    base = tomllib.loads(SCENARIO.read_text())
    one = 60.0
    ops = [dict(op, start_s=op["start_s"] + k * one) for k in range(int(seconds // one) + 1)
           for op in base["operator"] if op["start_s"] + k * one < seconds - 5]
    lines = [f'[run]\nname = "soak"\nduration_s = {seconds + 2}\nseed = 23\n',
             f"[payload]\ncable_length_m = {base['payload']['cable_length_m']}\n",
             f"[drives]\nwatchdog_s = {base['drives']['watchdog_s']}\n"]
    for e in base["pendant_events"]:
        lines.append("[[pendant_events]]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in e.items()))
    for op in ops:
        lines.append("[[operator]]\n" + "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in op.items()))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--out", default="build/bench/soak.json")
    parser.add_argument("--work", default="build/bench/soak-run")
    args = parser.parse_args(argv)
    how, why = netns.best_bus()
    print(f"soak: {why}; {args.seconds:g} s", flush=True)
    work = Path(args.work)
    scenario = soak_scenario(args.seconds, work / "soak.toml")
    before = cpu_times()
    if how == "virtual":
        print("soak: needs two processes on a bus (vcan0, or root for a namespace)", file=sys.stderr)
        return 2
    r = run_pair_on(how, str(scenario), work, "crane-soak", config=str(CONFIG), sim_priority=79,
                    timeout_s=args.seconds + 120)
    after = cpu_times()
    if not r.stats:
        print(f"soak: the firmware left no statistics:\n{r.firmware_out[-2000:]}", file=sys.stderr)
        return 1
    total = sum(after.values()) - sum(before.values())
    steal = after["steal"] - before["steal"]
    write_result({**result_keys(r), "steal_pct": round(100 * steal / max(total, 1), 3),
                  "steal_jiffies": steal}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
