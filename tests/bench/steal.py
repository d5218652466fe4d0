"""What a shared virtual machine's host does to it: steals a virtual CPU for a burst of
milliseconds at random times (steal time, the fourth-to-last column of /proc/stat's cpu
line). CI runs that failed the real-time HIL cases lost 2-6 % of the machine this way in
stalls that left SYNC 12-16 ms apart, and busy processes at normal priority cannot stand
in for it (the programs run under SCHED_FIFO, above them). This burner can: a process at
SCHED_FIFO 99 moves to a random core and spins there for the burst, above both programs.

    python tests/bench/steal.py --seconds 600 --burst-ms 20 --every-ms 400 --seed 1

Needs root (SCHED_FIFO); the kernel's real-time throttling (sched_rt_runtime_us, 95 %)
leaves the rest of each second to everything else."""
import argparse
import os
import random
import sys
import time


def burn(seconds: float, burst_ms: float, every_ms: float, seed: int) -> int:
    """Bursts of 0.5-1 x ``burst_ms`` at exponentially distributed gaps (mean
    ``every_ms``), each on a random core; returns the number of bursts."""
    rnd = random.Random(seed)
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
    cores = sorted(os.sched_getaffinity(0))
    end = time.monotonic() + seconds
    bursts = 0
    while time.monotonic() < end:
        time.sleep(rnd.expovariate(1000.0 / every_ms))
        os.sched_setaffinity(0, {rnd.choice(cores)})
        until = time.monotonic() + rnd.uniform(0.5, 1.0) * burst_ms / 1000.0
        while time.monotonic() < until:
            pass
        bursts += 1
    return bursts


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=600.0)
    p.add_argument("--burst-ms", type=float, default=20.0)
    p.add_argument("--every-ms", type=float, default=400.0)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    if os.geteuid() != 0:
        print("steal: needs root (SCHED_FIFO 99)", file=sys.stderr)
        return 2
    n = burn(args.seconds, args.burst_ms, args.every_ms, args.seed)
    print(f"steal: {n} bursts of up to {args.burst_ms:g} ms in {args.seconds:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
