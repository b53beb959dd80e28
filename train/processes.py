"""Where simulation episodes run (evaluation, data collection, PPO environments).

Two shapes of work go through this module, on either backend:
- `map_ordered`: independent items (one episode each), results in item order. Every worker
  builds its state once with `setup(*setup_args)` and then runs `run(state, item)`.
- `start_group`: long-lived workers, one object `make(*args)` each, whose methods the caller
  calls on all of them together (PPO's environment groups, one rollout per call).

The backend is local worker processes by default, or Ray when `Workers.ray` names a cluster
(`sli.train.cluster`, imported only then). Results do not depend on the backend: each item
depends on its own arguments only. A worker that dies is never skipped: Ray retries its episodes
elsewhere; otherwise `WorkerLost` says so.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import partial
from multiprocessing.context import BaseContext
from typing import Any, Protocol

# Imported once by the fork server, so each worker starts with the simulator already loaded.
# Torch is left out on purpose: a worker that needs it imports it fresh.
_PRELOAD = ["sli.train.evaluate", "sli.train.collect", "sli.train.envs"]
MAX_WORKERS = 4096  # local worker processes, or Ray workers (--ray): more than any cluster here


class WorkerLost(RuntimeError):
    """A worker died (killed, out of memory, its node gone) and its work was not redone."""


@dataclass(frozen=True)
class Workers:
    """`count` workers: local processes (`count` <= 1 maps in this process, and `count` 0 keeps
    PPO's environments in this process), or Ray workers when `ray` is an address, "auto" or
    "local"."""

    count: int = 1
    ray: str | None = None

    @classmethod
    def of(cls, workers: int | Workers) -> Workers:
        return workers if isinstance(workers, Workers) else cls(workers)


def worker_context() -> BaseContext:
    """Workers forked from a clean, single-threaded server process ("forkserver"), or spawned
    where the platform has none. Forking the caller itself would copy locks held by its other
    threads (zenoh's runtime, torch's thread pools) into children that can then hang on them."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(_PRELOAD)
    return context


def chunk_size(items: int, workers: int) -> int:
    """Items per hand-out: large enough to amortise the hand-out, small enough to balance."""
    return max(1, min(16, items // (4 * max(workers, 1))))


def map_ordered(
    workers: int | Workers,
    setup: Callable[..., Any],
    setup_args: tuple,
    run: Callable[[Any, Any], Any],
    items: Sequence,
    chunk: int = 0,
) -> Iterator:
    """`run(state, item)` for every item, in item order; `chunk` items per hand-out (0: picked
    from the number of items and workers). `setup`, `run` and the arguments must be picklable
    for more than one worker."""
    w = Workers.of(workers)
    chunk = chunk or chunk_size(len(items), w.count)
    if w.ray is not None:
        from sli.train import cluster

        yield from cluster.map_ordered(w, setup, setup_args, run, items, chunk)
        return
    if w.count <= 1:
        state = setup(*setup_args)
        for item in items:
            yield run(state, item)
        return
    with ProcessPoolExecutor(
        w.count, mp_context=worker_context(), initializer=_setup, initargs=(setup, setup_args)
    ) as pool:
        try:
            yield from pool.map(partial(_run, run), items, chunksize=chunk)
        except BrokenProcessPool:
            raise WorkerLost(
                "a worker process died (killed or out of memory); its episodes are lost"
            ) from None


_state: dict[str, Any] = {}


def _setup(setup: Callable[..., Any], setup_args: tuple) -> None:
    _state["state"] = setup(*setup_args)


def _run(run: Callable[[Any, Any], Any], item: Any) -> Any:
    return run(_state["state"], item)


class Group(Protocol):
    """Workers started by `start_group`: `call(method, args)` calls `method` on every worker
    with its own arguments, all at once, and returns the results in worker order."""

    pids: list[int]  # local worker processes (empty in this process and on Ray)

    def call(self, method: str, args: Sequence[tuple]) -> list: ...

    def close(self) -> None: ...


def start_group(workers: int | Workers, make: Callable[..., Any], args: Sequence[tuple]) -> Group:
    """One worker `make(*a)` per entry of `args`: in this process (`count` 0), one local
    process each, or one Ray actor each."""
    w = Workers.of(workers)
    if w.ray is not None:
        from sli.train import cluster

        return cluster.start_group(w, make, args)
    if w.count == 0:
        return _InProcess([make(*a) for a in args])
    return _Processes(make, args)


class _InProcess:
    def __init__(self, objects: list):
        self.objects = objects
        self.pids: list[int] = []

    def call(self, method: str, args: Sequence[tuple]) -> list:
        return [getattr(o, method)(*a) for o, a in zip(self.objects, args, strict=True)]

    def close(self) -> None:
        self.objects = []


class _Processes:
    def __init__(self, make: Callable[..., Any], args: Sequence[tuple]):
        context = worker_context()
        self._conns, self._procs = [], []
        for a in args:
            parent, child = context.Pipe()
            proc = context.Process(target=_serve, args=(child, make, a), daemon=True)
            proc.start()
            child.close()  # the parent's copy: a dead worker then reads as EOF, not a hang
            self._conns.append(parent)
            self._procs.append(proc)

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    def call(self, method: str, args: Sequence[tuple]) -> list:
        for conn, a in zip(self._conns, args, strict=True):
            conn.send((method, a))
        replies = []
        for k, conn in enumerate(self._conns):
            try:
                replies.append(conn.recv())
            except (EOFError, ConnectionError):
                raise WorkerLost(f"worker process {k} died (killed or out of memory)") from None
        # Every reply is read before raising, so that the next call reads its own replies.
        for ok, value in replies:
            if not ok:
                raise value
        return [value for _, value in replies]

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, ConnectionError):  # already gone
                conn.send(None)
        for proc in self._procs:
            proc.join(timeout=5)
        self._conns, self._procs = [], []


def _serve(conn, make: Callable[..., Any], args: tuple) -> None:
    """A worker process: answer `(method, args)` messages until `None`."""
    try:
        target, failure = make(*args), None
    except Exception as exc:  # reported at the first call, not as a dead worker
        target, failure = None, exc
    while (message := conn.recv()) is not None:
        method, a = message
        try:
            if failure is not None:
                raise failure
            conn.send((True, getattr(target, method)(*a)))
        except Exception as exc:  # the caller re-raises it, as if called in its own process
            conn.send((False, exc))
    conn.close()
