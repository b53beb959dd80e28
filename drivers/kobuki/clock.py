"""Base time → host time for Kobuki feedback frames.

The base stamps every frame with a 16-bit millisecond counter. The time a frame was read says
when the host got round to it, which is late by however long the frame waited in the port's
buffer: after the process was starved, a backlog from before a stall reads as fresh odometry.
`FrameClock` stamps a frame at its base time plus the smallest (receipt − base time) of the last
`window_s` of base time (the clocks' offset plus the link's least latency), and never later than
its receipt. A frame that waited in a buffer keeps the age it had; on a link that keeps up, the
stamps are the receipt times less their jitter.
"""

from __future__ import annotations

from collections import deque

from sli.drivers.counters import CounterUnwrapper

MODULUS_MS = 1 << 16
NS_PER_MS = 1_000_000
DEFAULT_WINDOW_S = 10.0  # long against a stall, short against the clocks' drift (~1 ms)


class FrameClock:
    def __init__(self, window_s: float = DEFAULT_WINDOW_S) -> None:
        self._window_ms = round(window_s * 1000)
        self._counter = CounterUnwrapper(MODULUS_MS)
        # (base ms, lag ns) of the window, lags increasing: the first is the window's minimum
        self._lags: deque[tuple[int, int]] = deque()

    def reset(self) -> None:
        """A new connection: the base may have restarted its counter."""
        self._counter = CounterUnwrapper(MODULUS_MS)
        self._lags.clear()

    def stamp(self, raw_ms: int, received_ns: int) -> int:
        """Host time of the frame stamped `raw_ms` by the base and read at `received_ns`."""
        base_ms = self._counter.unwrap(raw_ms)
        base_ns = base_ms * NS_PER_MS
        lag = received_ns - base_ns
        lags = self._lags
        while lags and lags[-1][1] >= lag:
            lags.pop()
        lags.append((base_ms, lag))
        while lags[0][0] < base_ms - self._window_ms:
            lags.popleft()
        return min(base_ns + lags[0][1], received_ns)
