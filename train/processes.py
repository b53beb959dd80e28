"""Worker processes for simulation episodes (evaluation, data collection, PPO environments)."""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import BaseContext

# Imported once by the fork server, so each worker starts with the simulator already loaded.
# Torch is left out on purpose: a worker that needs it imports it fresh.
_PRELOAD = ["sli.train.evaluate", "sli.train.collect", "sli.train.envs"]
MAX_WORKERS = 64  # simulation worker processes: more than any machine here has cores


def worker_context() -> BaseContext:
    """Workers forked from a clean, single-threaded server process ("forkserver"), or spawned
    where the platform has none. Forking the caller itself would copy locks held by its other
    threads (zenoh's runtime, torch's thread pools) into children that can then hang on them."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(_PRELOAD)
    return context
