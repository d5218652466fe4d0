"""Statistics of the 500 Hz loop: wake-up jitter, compute time, SYNC-to-command
latency, overruns and missed cycles (published in FW_LOOP_STATS, printed on
request and at exit)."""
from __future__ import annotations

from array import array
from dataclasses import dataclass

from drivers.frames import LoopStats


def _pct(sorted_values, q: float) -> float:
    if not sorted_values:
        return 0.0
    return sorted_values[min(len(sorted_values) - 1, int(q * len(sorted_values)))]


@dataclass
class Window:
    jitter_max_us: float = 0.0
    compute_max_us: float = 0.0
    latency_max_us: float = 0.0


class LoopStatistics:
    MAX_SAMPLES = 2_000_000  # 66 min at 500 Hz; beyond, the oldest half is dropped

    def __init__(self):
        self.jitter_us = array("d")
        self.compute_us = array("d")
        self.latency_us = array("d")
        self.cycles = 0
        self.overruns = 0
        self.overruns_in_row = 0
        self.missed_cycles = 0
        self.window = Window()

    def record(self, jitter_us: float, compute_us: float, latency_us: float, overrun: bool) -> None:
        self.cycles += 1
        for arr, v in ((self.jitter_us, jitter_us), (self.compute_us, compute_us),
                       (self.latency_us, latency_us)):
            if len(arr) >= self.MAX_SAMPLES:
                del arr[: self.MAX_SAMPLES // 2]
            arr.append(v)
        w = self.window
        w.jitter_max_us = max(w.jitter_max_us, jitter_us)
        w.compute_max_us = max(w.compute_max_us, compute_us)
        w.latency_max_us = max(w.latency_max_us, latency_us)
        if overrun:
            self.overruns += 1
            self.overruns_in_row += 1
        else:
            self.overruns_in_row = 0

    def frame(self) -> LoopStats:
        """FW_LOOP_STATS for the window since the last one; starts a new window."""
        w = self.window
        clip = lambda v, hi: int(min(max(v, 0), hi))  # noqa: E731
        frame = LoopStats(clip(w.jitter_max_us, 4095), clip(w.compute_max_us, 4095),
                          clip(w.latency_max_us, 4095), self.overruns % 4096,
                          self.missed_cycles % 65536)
        self.window = Window()
        return frame

    def summary(self) -> dict:
        out = {"cycles": self.cycles, "overruns": self.overruns, "missed_cycles": self.missed_cycles}
        for name, arr in (("jitter", self.jitter_us), ("compute", self.compute_us),
                          ("latency", self.latency_us)):
            s = sorted(arr)
            out[f"{name}_p50_us"] = round(_pct(s, 0.5), 1)
            out[f"{name}_p99_us"] = round(_pct(s, 0.99), 1)
            out[f"{name}_max_us"] = round(s[-1], 1) if s else 0.0
        return out

    def line(self) -> str:
        s = self.summary()
        return (f"cycles {s['cycles']}, missed {s['missed_cycles']}, overruns {s['overruns']}; "
                f"jitter p50/p99/max {s['jitter_p50_us']:.0f}/{s['jitter_p99_us']:.0f}/{s['jitter_max_us']:.0f} us; "
                f"compute {s['compute_p50_us']:.0f}/{s['compute_p99_us']:.0f}/{s['compute_max_us']:.0f} us; "
                f"latency {s['latency_p50_us']:.0f}/{s['latency_p99_us']:.0f}/{s['latency_max_us']:.0f} us")
