"""Ray as the other backend of `sli.train.processes`: episodes as Ray tasks, PPO's
environment groups as Ray actors (docs/cluster.md).

Ray comes with the `cluster` extra and is imported only when `--ray` is given. The address is
`HOST:PORT` of a running head, `auto` (the cluster this machine has joined, or RAY_ADDRESS), or
`local` (a private single-machine instance on loopback for this run). Connecting is bounded:
an address that does not answer is reported within `CONNECT_TIMEOUT_S`.

A task whose worker dies is resubmitted up to `TASK_RETRIES` times, to another worker if need
be; an episode depends on its seed only, so the redone episode is the same. An actor holds
environments mid-episode, so one that dies cannot be redone: `WorkerLost` reports it (PPO
resumes from its last saved iteration on a rerun).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import socket
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NoReturn

from sli.train.processes import WorkerLost, Workers

EXTRA = "pip install 'sli-runtime[cluster]'"
PROBE_TIMEOUT_S = 5.0  # TCP connect to the head
CONNECT_TIMEOUT_S = 15.0  # ray.init against an address, after the probe
TASK_RETRIES = 3


class ClusterUnavailable(ValueError):
    """Ray is missing, or the cluster cannot be reached: a usage error (exit status 2).
    `stuck`: Ray is still trying to connect in a thread that cannot be stopped, so the program
    must end at once (`exit_now`), not wait for it at interpreter exit."""

    def __init__(self, message: str, stuck: bool = False):
        super().__init__(message)
        self.stuck = stuck


def exit_now(status: int) -> NoReturn:
    """End the process now (after a stuck connection attempt); nothing has been written yet."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


def connect(address: str, cpus: int | None = None) -> int:
    """Join (or for `local` start) the cluster once per process; returns its number of CPUs.
    `cpus` sizes a `local` instance (default: this machine's cores)."""
    if importlib.util.find_spec("ray") is None:
        raise ClusterUnavailable(f"--ray needs Ray, which is not installed: {EXTRA}")
    if address == "local":
        # Read by Ray when it is imported: every address of a private instance is loopback.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # nothing leaves the machine unasked
    joined = sys.modules.get("ray")
    if joined is None or not joined.is_initialized():
        if address not in ("auto", "local"):
            _probe(address)  # before importing Ray, which alone takes seconds
        import ray

        if address == "local":
            ray.init(
                num_cpus=cpus or os.cpu_count(),
                include_dashboard=False,
                logging_level="ERROR",
                log_to_driver=False,
                _node_ip_address="127.0.0.1",
            )
        else:
            _init_within(ray, address, CONNECT_TIMEOUT_S)
    import ray

    return int(ray.cluster_resources().get("CPU", 0))


def _probe(address: str) -> None:
    """A plain TCP connect first: a wrong host or port fails in seconds, with the reason."""
    host, sep, port = address.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterUnavailable(f"--ray {address}: expected HOST:PORT, auto or local")
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT_S).close()
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise ClusterUnavailable(
            f"--ray {address}: cannot reach a Ray head there ({reason})"
        ) from None


def _init_within(ray, address: str, timeout_s: float) -> None:
    """`ray.init(address)` in a daemon thread: Ray itself retries for minutes."""
    failure: list[BaseException] = []

    def init() -> None:
        try:
            ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        except BaseException as exc:
            failure.append(exc)

    thread = threading.Thread(target=init, name="ray-connect", daemon=True)
    with _stderr_silenced():  # Ray's C++ client logs every retry there; the outcome is one line
        thread.start()
        thread.join(timeout_s)
    if thread.is_alive():
        message = f"--ray {address}: no Ray cluster answered in {timeout_s:.0f} s"
        raise ClusterUnavailable(message, stuck=True)
    if failure and address == "auto" and isinstance(failure[0], ConnectionError):
        raise ClusterUnavailable(
            "--ray auto: no Ray cluster found (this machine has joined none and RAY_ADDRESS is "
            "not set)"
        )
    if failure:
        first = (str(failure[0]).strip().splitlines() or [type(failure[0]).__name__])[0]
        raise ClusterUnavailable(f"--ray {address}: {first}")


@contextlib.contextmanager
def _stderr_silenced() -> Iterator[None]:
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _ray(workers: Workers):
    connect(workers.ray or "auto", workers.count or None)
    import ray

    return ray


def _get(ray, ref, what: str):
    """The value of `ref`; the episode's own exception as itself, a lost worker as WorkerLost."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        if isinstance(exc.cause, Exception):
            raise exc.cause from None
        raise
    except ray.exceptions.RayError as exc:
        first = (str(exc).strip().splitlines() or [""])[0]
        raise WorkerLost(
            f"{what} was lost on the Ray cluster ({type(exc).__name__}: {first})"
        ) from None


# ----- episodes as tasks -----

_states: dict[str, Any] = {}  # in each Ray worker process: the state of the current map


def _run_chunk(token: str, boxed: list, run: Callable[[Any, Any], Any], chunk: list) -> list:
    """A task: episodes `chunk` with the map's state, built once per worker process (the
    ObjectRef inside a list is fetched only on a worker that has no state yet)."""
    state = _states.get(token)
    if state is None:
        import ray

        _states.clear()  # a worker serves one map at a time
        setup, setup_args = ray.get(boxed[0])
        state = _states[token] = setup(*setup_args)
    return [run(state, item) for item in chunk]


def map_ordered(
    workers: Workers,
    setup: Callable[..., Any],
    setup_args: tuple,
    run: Callable[[Any, Any], Any],
    items: Sequence,
    chunk: int,
) -> Iterator:
    """`run(state, item)` over the cluster, at most `workers.count` tasks at a time, yielded
    in item order as soon as each is back."""
    ray = _ray(workers)
    task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(_run_chunk)
    token, boxed = uuid.uuid4().hex, [ray.put((setup, setup_args))]
    chunks = [list(items[i : i + chunk]) for i in range(0, len(items), chunk)]
    slots = max(1, workers.count)
    pending: dict = {}  # ObjectRef -> chunk index
    done: dict[int, list] = {}
    submitted = out = 0
    try:
        while out < len(chunks):
            # At most `slots` running and `slots` more waiting behind a slow earlier chunk.
            while submitted < len(chunks) and len(pending) < slots and len(done) < slots:
                pending[task.remote(token, boxed, run, chunks[submitted])] = submitted
                submitted += 1
            if out in done:
                yield from done.pop(out)
                out += 1
                continue
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ref)
            done[k] = _get(ray, ref, f"episodes {k * chunk}..{k * chunk + len(chunks[k]) - 1}")
    finally:
        for ref in pending:  # an early exit (an error, ^C) leaves nothing running
            ray.cancel(ref)


# ----- long-lived workers as actors -----


class _Host:
    """An actor holding one `make(*args)` object; no restarts (its state would be lost)."""

    def __init__(self, make: Callable[..., Any], args: tuple):
        self.target = make(*args)

    def call(self, method: str, args: tuple) -> Any:
        return getattr(self.target, method)(*args)


class RayGroup:
    """`processes.Group` over Ray actors, one CPU each."""

    def __init__(self, ray, make: Callable[..., Any], args: Sequence[tuple]):
        self.ray = ray
        host = ray.remote(num_cpus=1, max_restarts=0)(_Host)
        self.actors = [host.remote(make, a) for a in args]
        self.pids: list[int] = []  # on other nodes, perhaps: not this machine's processes

    def call(self, method: str, args: Sequence[tuple]) -> list:
        refs = [actor.call.remote(method, a) for actor, a in zip(self.actors, args, strict=True)]
        return [_get(self.ray, ref, f"worker {k}") for k, ref in enumerate(refs)]

    def close(self) -> None:
        for actor in self.actors:
            self.ray.kill(actor)
        self.actors = []


def start_group(workers: Workers, make: Callable[..., Any], args: Sequence[tuple]) -> RayGroup:
    return RayGroup(_ray(workers), make, args)
