"""Sensor-to-host time: 24-bit unwrap, TM1 median offset, drift tracking, honest stamps."""

from __future__ import annotations

from sli.drivers.hokuyo.timesync import (
    NS_PER_MS,
    RoundTrip,
    ScanClock,
    Unwrapper24,
    offset_from_round_trips,
)

WRAP = 1 << 24


def test_unwrap_continues_across_the_24_bit_wrap():
    u = Unwrapper24()
    raw = [WRAP - 50, WRAP - 25, WRAP - 1, 0, 24, 49, 74]
    assert [u.unwrap(r) for r in raw] == [
        WRAP - 50,
        WRAP - 25,
        WRAP - 1,
        WRAP,
        WRAP + 24,
        WRAP + 49,
        WRAP + 74,
    ]
    assert u.unwrap(70) == WRAP + 70  # a small step back is not a wrap


def test_median_offset_ignores_one_slow_round_trip():
    offset = 5_000_000_000
    trips = [
        RoundTrip(offset + ms * NS_PER_MS, offset + ms * NS_PER_MS + NS_PER_MS, ms)
        for ms in (100, 103, 106, 109)
    ]
    trips.append(RoundTrip(offset + 112 * NS_PER_MS, offset + 180 * NS_PER_MS, 112))
    # Midpoint of a 1 ms round trip is 0.5 ms after the send, the counter's true time too.
    assert offset_from_round_trips(trips) == offset


def test_scan_clock_tracks_drift_and_never_stamps_in_the_future():
    true_offset = 7_000_000_000
    latency = 27 * NS_PER_MS  # scan duration + transfer
    u = Unwrapper24()
    clock = ScanClock(true_offset, u, window=10)
    skew = 1.001  # the sensor counts 0.1 % fast: the offset must come down over time
    errors = []
    start = true_offset + 3000 * NS_PER_MS  # synced when the sensor read 3000 ms
    for k in range(200):
        host_step0 = start + k * 25 * NS_PER_MS
        sensor_ms = int(3000 + (host_step0 - start) / NS_PER_MS * skew) % WRAP
        received = host_step0 + latency + (k % 7) * NS_PER_MS  # jitter
        stamp = clock.stamp(sensor_ms, received)
        assert stamp <= received
        errors.append(stamp - host_step0)
    assert abs(errors[5]) < 2 * NS_PER_MS
    # Without tracking, 5 s at 0.1 % would be 5 ms off; with it, within a window's drift.
    assert max(abs(e) for e in errors[-50:]) < 2 * NS_PER_MS


def test_scan_clock_clamps_when_the_sync_was_wrong():
    u = Unwrapper24()
    clock = ScanClock(offset_ns=10**9 + 500 * NS_PER_MS, unwrapper=u, window=5)  # 0.5 s ahead
    for k in range(20):
        received = 10**9 + (1000 + k * 25) * NS_PER_MS + 20 * NS_PER_MS
        stamp = clock.stamp(1000 + k * 25, received)
        assert stamp <= received
