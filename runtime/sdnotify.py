"""A small sd_notify client: tells systemd the loop is ready, alive and stopping.

The service manager passes a datagram socket in `NOTIFY_SOCKET` (a filesystem path, or an abstract
name written `@name`) and, when `WatchdogSec=` is set, the watchdog period in `WATCHDOG_USEC` (and
optionally the process that must ping it in `WATCHDOG_PID`). Each state change is one datagram of
`KEY=value` lines. Outside systemd the variables are absent and every call is a cheap no-op.

The loop calls this on every tick, so nothing here blocks or raises: the socket is non-blocking,
and a send that fails (receiver gone, queue full) is counted in `errors` and dropped.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping

__all__ = ["SdNotifier"]


class SdNotifier:
    """Sends sd_notify messages to `address`; `address=None` makes every call a no-op."""

    def __init__(
        self,
        address: str | None,
        watchdog_usec: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._address = _socket_address(address) if address else None
        # sd_watchdog_enabled() asks for a ping at half the period; a late tick still fits.
        self._watchdog_interval_s = (
            watchdog_usec / 2e6 if watchdog_usec and watchdog_usec > 0 else None
        )
        self._clock = clock
        self._last_watchdog: float | None = None
        self._last_status: str | None = None
        self._sock: socket.socket | None = None
        self.sent = 0
        self.errors = 0
        if self._address is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError:
                self.errors += 1

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> SdNotifier:
        """Builds a notifier from `NOTIFY_SOCKET`, `WATCHDOG_USEC` and `WATCHDOG_PID`.

        An unset or unsupported socket address disables notification; a watchdog period meant for
        another process (WATCHDOG_PID) or one that does not parse disables the watchdog only.
        """
        env = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET", "")
        if not address.startswith(("/", "@")):
            address = ""
        return cls(address or None, _watchdog_usec_for_this_process(env))

    @property
    def enabled(self) -> bool:
        """True when a notification socket is configured and could be opened."""
        return self._sock is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """Seconds between watchdog pings (half of WATCHDOG_USEC), None when not watched."""
        return self._watchdog_interval_s if self.enabled else None

    def ready(self, status: str | None = None) -> bool:
        """READY=1: start-up finished (the loop runs); optionally with a status line."""
        if status is None:
            return self._send("READY=1")
        return self._send_status(_status_line(status), prefix="READY=1\n")

    def watchdog(self) -> bool:
        """WATCHDOG=1, at most once per `watchdog_interval_s`; safe to call on every tick.

        Returns True only when a ping was actually sent.
        """
        interval = self.watchdog_interval_s
        if interval is None:
            return False
        now = self._clock()
        if self._last_watchdog is not None and now - self._last_watchdog < interval:
            return False
        # A failed ping (queue full) is retried on the next call, not one interval later.
        if not self._send("WATCHDOG=1"):
            return False
        self._last_watchdog = now
        return True

    def status(self, text: str) -> bool:
        """STATUS=...: the one-line state `systemctl status` shows.

        A text equal to the last one sent is not sent again (returns False), so the loop may
        call this every tick; text that changes every tick (rates, counters) belongs at 1 Hz.
        """
        line = _status_line(text)
        return line != self._last_status and self._send_status(line)

    def stopping(self) -> bool:
        """STOPPING=1: shutdown has begun, so the manager does not mistake it for a hang."""
        return self._send("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SdNotifier:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _send_status(self, line: str, prefix: str = "") -> bool:
        sent = self._send(prefix + line)
        if sent:
            self._last_status = line
        return sent

    def _send(self, message: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto(message.encode("utf-8", "replace"), self._address)
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True


def _socket_address(address: str) -> str:
    # "@name" is Linux's abstract namespace: the kernel wants a leading NUL byte instead.
    return "\0" + address[1:] if address.startswith("@") else address


def _status_line(text: str) -> str:
    # A newline would start a new KEY=value field and could forge READY=1 or STOPPING=1.
    return "STATUS=" + " ".join(text.splitlines())


def _watchdog_usec_for_this_process(env: Mapping[str, str]) -> int | None:
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
        pid = int(env["WATCHDOG_PID"]) if env.get("WATCHDOG_PID") else os.getpid()
    except ValueError:
        return None
    return usec if usec > 0 and pid == os.getpid() else None
