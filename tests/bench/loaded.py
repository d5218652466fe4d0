"""The real-time HIL tests while the machine is loaded (make test-loaded): two busy
processes at normal priority keep both cores at 100 %, and the real-time cases
(both programs as deployed, SCHED_FIFO) run N times in a row; every run must pass."""
import argparse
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
    parser.add_argument("-k", default="realtime", help="which HIL tests (pytest -k)")
    args = parser.parse_args(argv)
    busy = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(args.busy)]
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
    print(f"test-loaded: {passed} of {len(results)} runs passed with {args.busy} busy processes")
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
