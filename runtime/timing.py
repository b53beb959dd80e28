"""Clocks and latency histograms for the fixed-rate loop.

The loop runs on absolute deadlines of a clock: the real monotonic clock on a robot, or a
virtual clock that jumps to each deadline when the simulator runs as fast as possible.
"""

from __future__ import annotations

import math
import time

import numpy as np


class RealClock:
    """Host monotonic time; sleeping waits for the deadline."""

    virtual = False

    @staticmethod
    def now_ns() -> int:
        return time.monotonic_ns()

    @staticmethod
    def sleep_until(deadline_ns: int) -> None:
        delay = deadline_ns - time.monotonic_ns()
        if delay > 0:
            time.sleep(delay / 1e9)


class VirtualClock:
    """Simulated time for `--fast`: time stands still while a tick computes and jumps to the
    next deadline on sleep, so stale-data checks and the simulator see the nominal rate."""

    virtual = True

    def __init__(self, start_ns: int = 0) -> None:
        self._now = start_ns

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, deadline_ns: int) -> None:
        self._now = max(self._now, deadline_ns)


class LatencyHistogram:
    """Log-spaced histogram of durations from 1 µs to 10 s (about 6 % per bin): O(1) to record,
    no allocation, quantiles good to one bin."""

    BINS_PER_DECADE = 40
    DECADES = 7  # 1 µs .. 10 s

    def __init__(self) -> None:
        n = self.BINS_PER_DECADE * self.DECADES + 1
        self.counts = [0] * n
        self.count = 0
        self.max_ns = 0

    def record(self, duration_ns: int) -> None:
        us = duration_ns / 1000.0
        index = int(math.log10(us) * self.BINS_PER_DECADE) + 1 if us >= 1.0 else 0
        self.counts[min(index, len(self.counts) - 1)] += 1
        self.count += 1
        if duration_ns > self.max_ns:
            self.max_ns = duration_ns

    def quantile_ms(self, q: float) -> float:
        """Upper edge of the bin holding quantile `q`, in ms (0.0 when empty)."""
        if self.count == 0:
            return 0.0
        target = q * self.count
        seen = 0
        for index, c in enumerate(self.counts):
            seen += c
            if seen >= target and c:
                upper_us = 10.0 ** (index / self.BINS_PER_DECADE)
                return min(upper_us, self.max_ns / 1000.0) / 1000.0
        return self.max_ns / 1e6

    def summary(self) -> dict[str, float]:
        return {
            "median_ms": round(self.quantile_ms(0.5), 4),
            "p99_ms": round(self.quantile_ms(0.99), 4),
            "max_ms": round(self.max_ns / 1e6, 4),
            "count": self.count,
        }

    def reset(self) -> None:
        self.counts = [0] * len(self.counts)
        self.count = 0
        self.max_ns = 0


class SampleRing:
    """The last `size` samples (float64), for exact percentiles of tick time and period."""

    def __init__(self, size: int = 1 << 16) -> None:
        # Written through now: np.zeros maps pages lazily, and a ring filling one page at a
        # time would fault in the loop and creep the resident size for its first 65,536 ticks.
        self._data = np.full(size, np.nan)
        self._n = 0

    def add(self, value: float) -> None:
        self._data[self._n % len(self._data)] = value
        self._n += 1

    def values(self) -> np.ndarray:
        return self._data[: min(self._n, len(self._data))]

    def percentile(self, q: float) -> float:
        values = self.values()
        return float(np.percentile(values, q)) if len(values) else 0.0
