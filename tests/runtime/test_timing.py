"""The loop's timing records: exact percentiles of the last samples, histogram quantiles, and
memory that is resident from the start instead of creeping while the loop runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from sli.runtime.timing import LatencyHistogram, SampleRing


def private_resident_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no RssAnon in /proc/self/status")


def test_a_ring_keeps_the_last_samples():
    ring = SampleRing(size=4)
    assert ring.percentile(50) == 0.0
    for value in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        ring.add(value)
    assert sorted(ring.values()) == [3.0, 4.0, 5.0, 6.0]
    assert ring.percentile(100) == 6.0
    assert ring.percentile(0) == 3.0


def test_a_ring_is_resident_before_the_loop_writes_it():
    size = 1 << 20  # 8 MiB of samples: far above what the rest of this test allocates
    ring = SampleRing(size=size)
    before = private_resident_bytes()
    for _ in range(size):
        ring.add(1.0)
    grown = private_resident_bytes() - before
    assert grown < 2 << 20, f"the loop faulted in the ring's pages: +{grown >> 10} KiB"


def test_histogram_quantiles_fall_in_the_right_bin():
    hist = LatencyHistogram()
    for _ in range(99):
        hist.record(1_000_000)  # 1 ms
    hist.record(20_000_000)  # one of 20 ms
    assert hist.quantile_ms(0.5) == pytest.approx(1.0, rel=0.07)
    assert hist.quantile_ms(1.0) == pytest.approx(20.0, rel=1e-9)  # capped at the maximum
    assert LatencyHistogram().quantile_ms(0.5) == 0.0
