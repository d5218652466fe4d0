"""What the benchmarks share: percentiles and writing build/bench/*.json."""
import json
import sys
from pathlib import Path


def percentile(values, q: float) -> float:
    """The q-quantile (0..1) of ``values`` by rank, no interpolation."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def summary_us(values, prefix: str = "") -> dict:
    """p50, p99, max and mean of timings in microseconds, rounded to 0.1 us."""
    return {f"{prefix}p50_us": round(percentile(values, 0.50), 1),
            f"{prefix}p99_us": round(percentile(values, 0.99), 1),
            f"{prefix}max_us": round(max(values), 1),
            f"{prefix}mean_us": round(sum(values) / len(values), 1)}


def write_result(result: dict, path: str) -> None:
    result = {**result, "python": sys.version.split()[0]}
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))
