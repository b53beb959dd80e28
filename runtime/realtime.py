"""Real-time scheduling for the loop: SCHED_FIFO and one pinned CPU, when the system allows."""

from __future__ import annotations

import os

FIFO_PRIORITY = 50  # above ordinary threads, below the kernel's own IRQ threads (50 is typical)


def make_realtime(cpu: int | None = None) -> str | None:
    """Pin this process to `cpu` (default: the last allowed CPU) and switch it to SCHED_FIFO.
    Returns None on success, else a one-line note of what was not permitted."""
    notes = []
    try:
        allowed = sorted(os.sched_getaffinity(0))
        target = allowed[-1] if cpu is None else cpu
        os.sched_setaffinity(0, {target})
    except (OSError, ValueError) as exc:
        notes.append(f"CPU affinity not set ({exc})")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (OSError, PermissionError) as exc:
        notes.append(f"SCHED_FIFO not permitted ({exc.strerror or exc})")
    return "; ".join(notes) or None
