"""Per-call timing shared by the benchmark scripts (run as `python benchmarks/NAME.py`)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def wall_and_cpu_us(
    call: Callable[[], object], n: int, warmup: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and on-CPU microseconds of each of `n` calls, after `warmup` untimed calls.
    On a loaded machine the two differ by the time the process was descheduled; the CPU figure
    is the cost of the work itself."""
    for _ in range(warmup):
        call()
    wall, cpu = np.empty(n), np.empty(n)
    for i in range(n):
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        call()
        cpu[i] = (time.thread_time_ns() - start_cpu) / 1e3
        wall[i] = (time.perf_counter_ns() - start) / 1e3
    return wall, cpu
