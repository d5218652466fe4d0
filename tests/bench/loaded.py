"""The real-time HIL tests while the machine is loaded (make test-loaded): two busy
processes at normal priority keep both cores at 100 %, a burner at SCHED_FIFO 99 steals
a core for bursts of up to 20 ms (tests/bench/steal.py: what the host's steal time did
to CI's runs; as root), and the real-time cases (both programs as deployed, SCHED_FIFO)
run N times in a row; every run must pass."""
import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent
BUSY = "while True:\n    pass\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--busy", type=int, default=2, help="busy processes (one per core)")
    parser.add_argument("--steal-ms", type=float, default=20.0,
                        help="bursts of the SCHED_FIFO 99 burner, every 400 ms on average (0: none; root only)")
    parser.add_argument("-k", default="realtime", help="which HIL tests (pytest -k)")
    args = parser.parse_args(argv)
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(args.busy)]
    if args.steal_ms > 0 and os.geteuid() == 0:
        busy.append(subprocess.Popen([sys.executable, str(ROOT / "tests" / "bench" / "steal.py"),
                                      "--seconds", "86400", "--burst-ms", str(args.steal_ms)]))
    elif args.steal_ms > 0:
        print("test-loaded: not root, no steal-time burner (SCHED_FIFO 99 needs it)", flush=True)
    results = []
    try:
        for run in range(1, args.runs + 1):
            t0 = time.monotonic()
            proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                   "tests/test_hil.py", "-k", args.k], cwd=ROOT, capture_output=True, text=True)
            tail = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:]
            results.append(proc.returncode)
            print(f"loaded run {run}/{args.runs}: {'passed' if proc.returncode == 0 else 'FAILED'} "
                  f"({time.monotonic() - t0:.0f} s): {tail}", flush=True)
            if proc.returncode != 0:
                print(proc.stdout[-4000:], flush=True)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    passed = sum(1 for rc in results if rc == 0)
    print(f"test-loaded: {passed} of {len(results)} runs passed with {args.busy} busy processes"
          + (f" and {args.steal_ms:g} ms steal bursts" if args.steal_ms > 0 and os.geteuid() == 0 else ""))
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
