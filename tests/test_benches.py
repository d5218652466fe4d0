"""Every benchmark still runs (briefly) on the current network and code: a bench that
breaks is found here, not when its figures are wanted. No timing is judged here: the
benches report their figures (build/bench/*.json), on a quiet machine."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("bench,args,keys", [
    ("bench_codec.py", ["--cycles", "300"], {"p50_us", "p99_us", "frames_per_cycle"}),
    ("bench_cycle.py", ["--cycles", "300"], {"p50_us", "p99_us", "cycles"}),
    ("bench_sim.py", ["--seconds", "3"], {"p50_us", "p99_us", "firmware_faults"}),
    ("bench_replay.py", ["--seconds", "6"], {"cycles_per_s", "realtime_factor"}),
])
def test_each_bench_runs_and_writes_its_figures(tmp_path, bench, args, keys):
    out = tmp_path / "bench.json"
    extra = ["--trace", str(tmp_path / "trace.log")] if bench == "bench_replay.py" else []
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "bench" / bench), *args, *extra, "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    figures = json.loads(out.read_text())
    assert keys <= set(figures), figures
    if bench == "bench_sim.py":
        assert figures["firmware_faults"] == 0
