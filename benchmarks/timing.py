"""Per-call timing shared by the benchmark scripts (run as `python benchmarks/NAME.py`)."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

import numpy as np


def pin_to_one_core() -> str:
    """Pin this process to the last allowed core; the line that says so and how busy the
    machine is, for the benchmark's first line."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    return (
        f"{platform.machine()}, {os.cpu_count()} CPUs, pinned to one, load average "
        f"{os.getloadavg()[0]:.2f}; python {platform.python_version()}, numpy {np.__version__}"
    )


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


class MethodCpuTimer:
    """On-CPU time spent in chosen methods, by label, while the timer is entered: each
    (class, method name) is wrapped at class level, so objects made inside (a new episode's
    world) are timed too. Nested timed calls count in both labels."""

    def __init__(self, methods: dict[str, tuple[type, str]]):
        self.methods = methods
        self.ns = dict.fromkeys(methods, 0)
        self._saved: list[tuple[type, str, object]] = []

    def __enter__(self) -> MethodCpuTimer:
        for label, (cls, name) in self.methods.items():
            original = cls.__dict__[name]
            self._saved.append((cls, name, original))
            setattr(cls, name, self._timed(label, original))
        return self

    def __exit__(self, *exc: object) -> None:
        for cls, name, original in reversed(self._saved):
            setattr(cls, name, original)
        self._saved.clear()

    def _timed(self, label: str, method: Callable) -> Callable:
        def timed(*args, **kwargs):
            start = time.thread_time_ns()
            try:
                return method(*args, **kwargs)
            finally:
                self.ns[label] += time.thread_time_ns() - start

        return timed
