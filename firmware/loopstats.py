"""Statistics of the 500 Hz loop: wake-up jitter, compute time, SYNC-to-command
latency, reaction time, the age of the data each step used, overruns and
missed cycles (published in FW_LOOP_STATS, printed on request and at exit).

Every figure goes into a fixed-bin histogram: recording one sample is O(1) and
reading the percentiles is O(bins), whatever the run length, so reading them
never stalls the loop (a sorted array of samples did, more with every minute).
"""
from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from itertools import accumulate

from drivers.frames import LoopStats


class Histogram:
    """Durations in microseconds in fixed, logarithmically spaced bins, each 2 % wide
    (below 1 us one bin, beyond 10 s one more): recording is O(1), a percentile is
    the upper edge of its bin, within one bin's width (2 %) of the truth; the
    maximum is kept exactly."""

    RATIO = 1.02
    TOP_US = 1e7

    def __init__(self):
        self._scale = 1.0 / math.log(self.RATIO)
        self.bins = int(math.ceil(math.log(self.TOP_US) * self._scale)) + 1
        self.counts = [0] * (self.bins + 1)  # the last: beyond TOP_US
        self.n = 0
        self.max_us = 0.0

    def record(self, us: float) -> None:
        if not us >= 1.0:  # below 1 us, negative, or NaN (nothing measured: not counted)
            if us != us:
                return
            i = 0
        elif us >= self.TOP_US:
            i = self.bins  # beyond the top (infinite included)
        else:
            i = min(int(math.log(us) * self._scale), self.bins)
        self.counts[i] += 1
        self.n += 1
        if us > self.max_us:
            self.max_us = us

    def percentiles(self, *qs: float) -> list[float]:
        """The q-quantiles (0..1): one cumulative sum over the bins, then a bisection each."""
        if not self.n:
            return [0.0 for _ in qs]
        cumulative = list(accumulate(self.counts))
        out = []
        for q in qs:
            i = bisect_left(cumulative, min(self.n, max(1, math.ceil(q * self.n))))
            out.append(min(self.RATIO ** (i + 1), self.max_us) if i < self.bins else self.max_us)
        return out

    def percentile(self, q: float) -> float:
        return self.percentiles(q)[0]


@dataclass
class Window:
    jitter_max_us: float = 0.0
    compute_max_us: float = 0.0
    latency_max_us: float = 0.0


FIGURES = ("jitter", "compute", "latency", "reaction", "data_age")


def _us(v) -> str:
    return v if isinstance(v, str) else f"{v:.0f}"


class LoopStatistics:
    def __init__(self):
        self.hist = {name: Histogram() for name in FIGURES}
        self.cycles = 0
        self.overruns = 0
        self.overruns_in_row = 0
        self.missed_cycles = 0
        self.late_frames = 0
        self.window = Window()

    def record(self, jitter_us: float, compute_us: float, latency_us: float, overrun: bool,
               reaction_us: float = float("nan"), data_age_us: float = float("nan")) -> None:
        self.cycles += 1
        h = self.hist
        h["jitter"].record(jitter_us)
        h["compute"].record(compute_us)
        h["latency"].record(latency_us)
        h["reaction"].record(reaction_us)
        h["data_age"].record(data_age_us)
        w = self.window
        if jitter_us > w.jitter_max_us:
            w.jitter_max_us = jitter_us
        if compute_us > w.compute_max_us:
            w.compute_max_us = compute_us
        if latency_us > w.latency_max_us:
            w.latency_max_us = latency_us
        if overrun:
            self.overruns += 1
            self.overruns_in_row += 1
        else:
            self.overruns_in_row = 0

    def frame(self) -> LoopStats:
        """FW_LOOP_STATS for the window since the last one; starts a new window."""
        w = self.window
        clip = lambda v, hi: int(min(max(v, 0), hi))
        frame = LoopStats(clip(w.jitter_max_us, 4095), clip(w.compute_max_us, 4095),
                          clip(w.latency_max_us, 4095), self.overruns % 4096,
                          self.missed_cycles % 65536)
        self.window = Window()
        return frame

    def summary(self) -> dict:
        out = {"cycles": self.cycles, "overruns": self.overruns, "missed_cycles": self.missed_cycles,
               "late_frames": self.late_frames}
        for name, h in self.hist.items():
            if not h.n:  # nothing measured (no node answered): not a zero
                out[f"{name}_p50_us"] = out[f"{name}_p99_us"] = out[f"{name}_max_us"] = None
                continue
            p50, p99 = h.percentiles(0.5, 0.99)
            out[f"{name}_p50_us"] = round(p50, 1)
            out[f"{name}_p99_us"] = round(p99, 1)
            out[f"{name}_max_us"] = round(h.max_us, 1)
        return out

    def line(self) -> str:
        s = {k: ("n/a" if v is None else v) for k, v in self.summary().items()}
        return (f"cycles {s['cycles']}, missed {s['missed_cycles']}, overruns {s['overruns']}, "
                f"late frames {s['late_frames']}; p50/p99/max: "
                f"jitter {_us(s['jitter_p50_us'])}/{_us(s['jitter_p99_us'])}/{_us(s['jitter_max_us'])} us; "
                f"compute {_us(s['compute_p50_us'])}/{_us(s['compute_p99_us'])}/{_us(s['compute_max_us'])} us; "
                f"latency {_us(s['latency_p50_us'])}/{_us(s['latency_p99_us'])}/{_us(s['latency_max_us'])} us; "
                f"reaction {_us(s['reaction_p50_us'])}/{_us(s['reaction_p99_us'])}/{_us(s['reaction_max_us'])} us; "
                f"data age {_us(s['data_age_p50_us'])}/{_us(s['data_age_p99_us'])}/{_us(s['data_age_max_us'])} us")
