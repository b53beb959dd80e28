"""sd_notify client against real AF_UNIX datagram sockets (filesystem path and abstract name)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from sli.runtime.sdnotify import SdNotifier


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _receiver(address: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(1.0)
    return sock


def _drain(sock: socket.socket) -> list[bytes]:
    """Every datagram already queued on `sock`, without waiting for more."""
    sock.setblocking(False)
    messages = []
    try:
        while True:
            messages.append(sock.recv(4096))
    except BlockingIOError:
        return messages
    finally:
        sock.settimeout(1.0)


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    address = str(tmp_path / "notify")
    sock = _receiver(address)
    yield address, sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"sli-test-notify-{uuid.uuid4().hex}"
    sock = _receiver("\0" + name)
    yield "@" + name, sock
    sock.close()


@pytest.mark.parametrize("which", ["path_socket", "abstract_socket"])
def test_ready_status_stopping_arrive_as_datagrams(which: str, request) -> None:
    address, sock = request.getfixturevalue(which)
    with SdNotifier.from_env({"NOTIFY_SOCKET": address}) as notifier:
        assert notifier.enabled
        assert notifier.ready()
        assert sock.recv(4096) == b"READY=1"
        assert notifier.ready(status="loop running at 60 Hz")
        assert sock.recv(4096) == b"READY=1\nSTATUS=loop running at 60 Hz"
        assert notifier.status("kobuki: reconnecting")
        assert sock.recv(4096) == b"STATUS=kobuki: reconnecting"
        assert notifier.stopping()
        assert sock.recv(4096) == b"STOPPING=1"
        assert (notifier.sent, notifier.errors) == (4, 0)


def test_status_newlines_cannot_forge_other_fields(path_socket) -> None:
    address, sock = path_socket
    notifier = SdNotifier.from_env({"NOTIFY_SOCKET": address})
    assert notifier.status("bad\nREADY=1\nSTOPPING=1")
    assert sock.recv(4096) == b"STATUS=bad READY=1 STOPPING=1"


def test_watchdog_is_rate_limited_to_half_the_period(path_socket) -> None:
    address, sock = path_socket
    clock = FakeClock()
    notifier = SdNotifier(address, watchdog_usec=2_000_000, clock=clock)
    assert notifier.watchdog_interval_s == pytest.approx(1.0)
    sent_at = []
    # A 60 Hz loop calling on every tick for 3.5 s.
    for tick in range(210):
        clock.now = 100.0 + tick / 60
        if notifier.watchdog():
            sent_at.append(tick)
    assert sent_at == [0, 60, 120, 180]
    assert _drain(sock) == [b"WATCHDOG=1"] * 4


def test_unchanged_status_is_sent_once(path_socket) -> None:
    address, sock = path_socket
    notifier = SdNotifier.from_env({"NOTIFY_SOCKET": address})
    assert notifier.ready(status="running")
    assert not notifier.status("running")
    assert notifier.status("kobuki lost")
    assert not notifier.status("kobuki lost")
    assert notifier.status("running")
    assert _drain(sock) == [b"READY=1\nSTATUS=running", b"STATUS=kobuki lost", b"STATUS=running"]


def _fill_queue(notifier: SdNotifier) -> None:
    while notifier.stopping():
        pass


def test_dropped_messages_are_not_remembered_as_sent(path_socket) -> None:
    address, sock = path_socket
    clock = FakeClock()
    notifier = SdNotifier(address, watchdog_usec=2_000_000, clock=clock)
    _fill_queue(notifier)
    assert not notifier.status("degraded")
    assert not notifier.watchdog()
    _drain(sock)
    # Same instant: the dropped ping and the dropped status go out now, not an interval later.
    assert notifier.status("degraded")
    assert notifier.watchdog()
    assert _drain(sock) == [b"STATUS=degraded", b"WATCHDOG=1"]


def test_watchdog_with_the_real_clock(path_socket) -> None:
    address, sock = path_socket
    notifier = SdNotifier.from_env({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "200000"})
    assert notifier.watchdog_interval_s == pytest.approx(0.1)
    start = time.monotonic()
    while time.monotonic() - start < 0.35:
        notifier.watchdog()
        time.sleep(0.002)
    pings = _drain(sock)
    # Pings are at least 0.1 s apart, so 0.35 s holds at most four; the first is immediate.
    assert 1 <= len(pings) <= 4
    assert set(pings) == {b"WATCHDOG=1"}


def test_watchdog_pid_of_another_process_disables_only_the_watchdog(path_socket) -> None:
    address, sock = path_socket
    env = {"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}
    notifier = SdNotifier.from_env(env)
    assert notifier.watchdog_interval_s is None
    assert not notifier.watchdog()
    assert notifier.ready()
    assert _drain(sock) == [b"READY=1"]

    mine = SdNotifier.from_env({**env, "WATCHDOG_PID": str(os.getpid())})
    assert mine.watchdog_interval_s == pytest.approx(1.0)
    assert mine.watchdog()
    assert sock.recv(4096) == b"WATCHDOG=1"


@pytest.mark.parametrize(
    "env",
    [
        {},
        {"NOTIFY_SOCKET": ""},
        {"NOTIFY_SOCKET": "relative/path"},
        {"NOTIFY_SOCKET": "vsock:2:1234"},
    ],
)
def test_no_usable_socket_is_a_silent_no_op(env: dict[str, str]) -> None:
    notifier = SdNotifier.from_env({**env, "WATCHDOG_USEC": "2000000"})
    assert not notifier.enabled
    assert notifier.watchdog_interval_s is None
    assert not notifier.ready()
    assert not notifier.watchdog()
    assert not notifier.status("x")
    assert not notifier.stopping()
    assert (notifier.sent, notifier.errors) == (0, 0)


def test_bad_watchdog_usec_keeps_notifications(path_socket) -> None:
    address, sock = path_socket
    for usec in ("", "soon", "0", "-5"):
        notifier = SdNotifier.from_env({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": usec})
        assert notifier.watchdog_interval_s is None
        assert not notifier.watchdog()
        assert notifier.status(usec)
    assert len(_drain(sock)) == 4


def test_unreachable_sockets_count_errors_and_never_raise(tmp_path: Path) -> None:
    missing = SdNotifier.from_env({"NOTIFY_SOCKET": str(tmp_path / "absent")})
    abstract = SdNotifier.from_env({"NOTIFY_SOCKET": f"@sli-absent-{uuid.uuid4().hex}"})
    # A socket file whose receiver has gone (systemd restarted, say): connection refused.
    stale_path = str(tmp_path / "stale")
    _receiver(stale_path).close()
    stale = SdNotifier.from_env({"NOTIFY_SOCKET": stale_path, "WATCHDOG_USEC": "1000000"})
    for notifier in (missing, abstract, stale):
        assert notifier.enabled
        assert not notifier.ready()
        assert not notifier.status("x")
        assert not notifier.stopping()
        assert notifier.errors == 3 and notifier.sent == 0
    assert not stale.watchdog()
    assert stale.errors == 4


def test_full_receiver_queue_drops_instead_of_blocking(path_socket) -> None:
    address, sock = path_socket
    notifier = SdNotifier.from_env({"NOTIFY_SOCKET": address})
    start = time.monotonic()
    for i in range(2000):
        notifier.status(f"tick {i}")
    elapsed = time.monotonic() - start
    # Nobody reads: the kernel queue fills after a few datagrams and the rest are dropped.
    assert notifier.errors > 0
    assert notifier.sent + notifier.errors == 2000
    assert elapsed < 5.0
    assert len(_drain(sock)) == notifier.sent


def test_closed_notifier_is_a_no_op(path_socket) -> None:
    address, _ = path_socket
    notifier = SdNotifier.from_env({"NOTIFY_SOCKET": address})
    notifier.close()
    notifier.close()
    assert not notifier.enabled
    assert not notifier.ready()


def test_from_env_reads_the_process_environment(path_socket, monkeypatch) -> None:
    address, sock = path_socket
    monkeypatch.setenv("NOTIFY_SOCKET", address)
    monkeypatch.setenv("WATCHDOG_USEC", "3000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    notifier = SdNotifier.from_env()
    assert notifier.watchdog_interval_s == pytest.approx(1.5)
    assert notifier.ready()
    assert sock.recv(4096) == b"READY=1"


def test_import_needs_neither_torch_nor_python_systemd() -> None:
    code = (
        "import sys, sli.runtime.sdnotify; "
        "bad = {'torch', 'systemd'} & set(sys.modules); "
        "sys.exit(f'imported {sorted(bad)}' if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
