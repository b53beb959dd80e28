"""Real zenoh sessions on loopback for tests: explicit tcp/127.0.0.1 endpoints on free ports,
multicast scouting off, so that tests never see (or disturb) other zenoh nodes."""

from __future__ import annotations

import json
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import zenoh

from sli.runtime.zenoh_session import ZenohOptions, build_config, open_session

CLI = (sys.executable, "-m", "sli.runtime.telemetry_cli")


def loopback_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def cli_flags(endpoint: str) -> list[str]:
    """The sli-telemetry / sli-runtime flags that reach a session listening on `endpoint`."""
    return ["--connect", endpoint, "--no-multicast"]


@contextmanager
def listening(endpoint: str) -> Iterator[zenoh.Session]:
    session = open_session(ZenohOptions(listen=(endpoint,), multicast=False))
    try:
        yield session
    finally:
        session.close()


@contextmanager
def connected(endpoint: str, zid: str | None = None) -> Iterator[zenoh.Session]:
    """A peer connected to `endpoint`, optionally with a fixed zenoh id (hex)."""
    config = build_config(ZenohOptions(connect=(endpoint,), multicast=False))
    # No scouting pause at open: the endpoint is explicit, and tests wait for matching instead.
    config.insert_json5("scouting/delay", "0")
    if zid is not None:
        config.insert_json5("id", json.dumps(zid))
    session = zenoh.open(config)
    try:
        yield session
    finally:
        session.close()


def wait_for(predicate: Callable[[], object], timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def handled(session: zenoh.Session, robot_id: str) -> bool:
    """Ask robot `robot_id` for its status from `session`; True once it answered. One link
    carries both in order, so whatever `session` sent the robot before has been handled by
    then: a test waits on this, not a fixed sleep, before it checks that something was not
    taken."""
    return any(reply.ok is not None for reply in session.get(f"sli/{robot_id}/status"))


class Collector:
    """A subscriber callback that keeps decoded JSON messages (and their samples' QoS and
    declared encoding)."""

    def __init__(self) -> None:
        self.messages: list[dict] = []
        self.congestion: list[zenoh.CongestionControl] = []
        self.encodings: list[str] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        self.congestion.append(sample.congestion_control)
        self.encodings.append(str(sample.encoding))
        self.messages.append(json.loads(sample.payload.to_bytes()))

    def kinds(self) -> list[str]:
        return [message.get("kind", "") for message in self.messages]
