"""Input shaping of the autonomous reference (beyond the paper, SPEC 5 and ref. [17]).

A ZV shaper convolves the reference with two impulses half a pendulum period
apart, a ZVD shaper with three, a period in all: the sway the first impulse
starts, the later ones cancel. The period comes from the measured cable
length every cycle, so the shaper adapts to the length like the gains do. The
pendulum's own damping is negligible: the impulses are 1/2, 1/2 and
1/4, 1/2, 1/4.
"""
from __future__ import annotations

import math

from ..units import G

IMPULSES = {"zv": ((0.0, 0.5), (0.5, 0.5)), "zvd": ((0.0, 0.25), (0.5, 0.5), (1.0, 0.25))}


class ReferenceShaper:
    """Shapes a sampled signal with impulses spaced by the pendulum period."""

    def __init__(self, kind: str, dt_s: float, longest_length_m: float):
        self.impulses = IMPULSES.get(kind, ((0.0, 1.0),))
        self.active = kind in IMPULSES
        self.dt_s = dt_s
        longest_period = 2 * math.pi * math.sqrt(longest_length_m / G)
        self._history = [0.0] * ((int(longest_period / dt_s) + 4) if self.active else 2)
        self._head = 0
        self._flat_at: float | None = 0.0

    def reset(self, value: float) -> None:
        """Forget the past: as if the input had always been ``value`` (filled lazily,
        this is called every cycle the shaper is not in use)."""
        self._flat_at = value

    def _past(self, samples: float) -> float:
        """The input ``samples`` cycles ago, linearly interpolated."""
        n = len(self._history)
        samples = min(samples, n - 2)
        k = int(samples)
        frac = samples - k
        a = self._history[(self._head - k) % n]
        b = self._history[(self._head - k - 1) % n]
        return a + frac * (b - a)

    def step(self, value: float, length_m: float) -> float:
        if not self.active:
            return value
        if self._flat_at is not None:
            self._history = [self._flat_at] * len(self._history)
            self._flat_at = None
        self._head = (self._head + 1) % len(self._history)
        self._history[self._head] = value
        period_samples = 2 * math.pi * math.sqrt(length_m / G) / self.dt_s
        return sum(w * self._past(t * period_samples) for t, w in self.impulses)
