"""Kobuki frames are stamped at the base's time: a frame that waited in the port's buffer (the
host process starved while the base stalled) keeps its age instead of reading as fresh."""

from __future__ import annotations

from itertools import pairwise

from sli.drivers.kobuki.clock import MODULUS_MS, FrameClock
from sli.drivers.kobuki.codec import BasicSensor, encode_records
from sli.drivers.kobuki.session import KobukiSession

MS = 1_000_000
OFFSET_NS = 7_000_000_000  # host time when the base's counter read 0
LATENCY_NS = 2 * MS


def test_a_link_that_keeps_up_is_stamped_at_its_fastest_receipt():
    clock = FrameClock()
    jitter = [0, 3, 1, 0, 5, 2] * 10
    stamps = [
        clock.stamp(20 * k, OFFSET_NS + 20 * k * MS + LATENCY_NS + j * MS)
        for k, j in enumerate(jitter)
    ]
    expected = [OFFSET_NS + 20 * k * MS + LATENCY_NS for k in range(len(jitter))]
    assert stamps == expected


def test_a_backlog_read_at_once_keeps_the_ages_of_its_frames():
    clock = FrameClock()
    for k in range(50):  # a second at 50 Hz, read as it came
        clock.stamp(20 * k, OFFSET_NS + 20 * k * MS + LATENCY_NS)
    late = OFFSET_NS + 2_000 * MS  # the host wakes one second late and reads 3 frames at once
    stamps = [clock.stamp(20 * k, late) for k in (50, 51, 52)]
    assert stamps == [OFFSET_NS + 20 * k * MS + LATENCY_NS for k in (50, 51, 52)]
    assert max(stamps) < late - 900 * MS


def test_stamps_are_never_later_than_the_receipt_and_the_counter_wraps():
    clock = FrameClock()
    start = MODULUS_MS - 100  # the 16-bit counter wraps after the fifth frame
    received = [OFFSET_NS + k * 20 * MS for k in range(12)]
    stamps = [clock.stamp((start + 20 * k) % MODULUS_MS, t) for k, t in enumerate(received)]
    assert all(s <= t for s, t in zip(stamps, received, strict=True))
    assert all(b - a == 20 * MS for a, b in pairwise(stamps))


def test_a_new_connection_starts_the_clock_afresh():
    clock = FrameClock()
    for k in range(10):
        clock.stamp(30_000 + 20 * k, OFFSET_NS + 20 * k * MS)
    clock.reset()  # the base restarted: its counter begins again near 0
    now = OFFSET_NS + 5_000 * MS
    assert clock.stamp(40, now) == now


def _frame(base_ms: int) -> bytes:
    basic = BasicSensor(base_ms, 0, 0, 0, 100, 100, 0, 0, 0, 0, 160, 0)
    return encode_records(basic)


def test_odometry_from_a_backlog_is_as_old_as_the_base_says():
    session = KobukiSession()  # passive: frames count at once
    for k in range(50):
        session.feed(_frame(20 * k), OFFSET_NS + 20 * k * MS + LATENCY_NS)
    assert session.odometry is not None
    assert session.odometry.stamp_ns == OFFSET_NS + 49 * 20 * MS + LATENCY_NS
    # The base stalls after one more frame; the host reads it one second later.
    read_at = OFFSET_NS + 2_000 * MS
    session.feed(_frame(1_000), read_at)
    assert session.odometry.stamp_ns == OFFSET_NS + 1_000 * MS + LATENCY_NS
    assert read_at - session.odometry.stamp_ns > 0.9e9  # stale for a 0.1 s odometry timeout
