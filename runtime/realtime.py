"""Real-time scheduling for the loop: SCHED_FIFO, one pinned CPU and locked memory, when the
system allows (the systemd unit grants LimitRTPRIO and LimitMEMLOCK)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os

FIFO_PRIORITY = 50  # above ordinary threads, below the kernel's own IRQ threads (50 is typical)
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4  # <sys/mman.h>


def make_realtime(cpu: int | None = None) -> str | None:
    """Pin this process to `cpu` (default: the last allowed CPU), lock its memory (no page
    faults in the loop) and switch it to SCHED_FIFO. Returns None on success, else a one-line
    note of what was not permitted; the loop runs either way."""
    notes = []
    try:
        allowed = sorted(os.sched_getaffinity(0))
        target = allowed[-1] if cpu is None else cpu
        os.sched_setaffinity(0, {target})
    except (OSError, ValueError) as exc:
        notes.append(f"CPU affinity not set ({exc})")
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    # ONFAULT: lock pages as they are used, not every mapping up front (reserved thread stacks
    # of onnxruntime and zenoh would otherwise double the resident memory).
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) != 0:
        notes.append(f"memory not locked ({os.strerror(ctypes.get_errno())})")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except OSError as exc:
        notes.append(f"SCHED_FIFO not permitted ({exc.strerror or exc})")
    return "; ".join(notes) or None
