"""Sensor time → host time for a Hokuyo.

The sensor stamps each scan with a 24-bit millisecond counter (taken at step 0) that wraps every
≈ 4.66 h. `Unwrapper24` extends it to a monotonic count; `offset_from_round_trips` estimates the
host-minus-sensor offset from TM1 round trips (median of the midpoints, robust to one slow
reply); `ScanClock` then tracks drift while streaming with the minimum-latency envelope of
(receipt time − sensor time), and never stamps a scan later than the moment it was received.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from sli.drivers.counters import CounterUnwrapper
from sli.drivers.hokuyo.scip import TIMESTAMP_MODULUS

NS_PER_MS = 1_000_000


class Unwrapper24(CounterUnwrapper):
    """Unwraps the sensor's 24-bit millisecond counter."""

    def __init__(self) -> None:
        super().__init__(TIMESTAMP_MODULUS)


@dataclass(frozen=True, slots=True)
class RoundTrip:
    sent_ns: int  # host time just before the TM1 command was written
    received_ns: int  # host time its reply was read
    sensor_ms: int  # unwrapped sensor time in the reply


def offset_from_round_trips(trips: list[RoundTrip]) -> int:
    """Host-minus-sensor offset in ns: median over round trips of (midpoint − sensor time)."""
    if not trips:
        raise ValueError("time sync needs at least one TM1 round trip")
    # The counter shows whole elapsed milliseconds: its true time is half a count later.
    offsets = [
        (t.sent_ns + t.received_ns) // 2 - t.sensor_ms * NS_PER_MS - NS_PER_MS // 2 for t in trips
    ]
    return int(statistics.median(offsets))


class ScanClock:
    """Stamps scans in host time: sensor time + offset, the offset re-estimated every `window`
    scans from the smallest (receipt − sensor time) seen, minus the latency measured over the
    first window right after the TM sync. Stamps are clamped to the receipt time: a scan is
    never reported newer than it is, so the runtime's scan-age check stays honest."""

    def __init__(self, offset_ns: int, unwrapper: Unwrapper24, window: int = 40) -> None:
        """`unwrapper` is the one the TM1 replies went through, so that sync and scans count
        sensor time from the same origin even when the counter wrapped in between."""
        self.offset_ns = offset_ns
        self._window = max(window, 1)
        self._latency_ns: int | None = None  # fixed after the first window
        self._window_min: int | None = None
        self._count = 0
        self._unwrapper = unwrapper

    def stamp(self, raw_ms: int, received_ns: int) -> int:
        sensor_ns = self._unwrapper.unwrap(raw_ms) * NS_PER_MS
        lag = received_ns - sensor_ns  # true offset + latency (≥ the minimum latency)
        self._window_min = lag if self._window_min is None else min(self._window_min, lag)
        self._count += 1
        if self._count % self._window == 0:
            if self._latency_ns is None:
                self._latency_ns = max(self._window_min - self.offset_ns, 0)
            self.offset_ns = self._window_min - self._latency_ns
            self._window_min = None
        return min(sensor_ns + self.offset_ns, received_ns)
