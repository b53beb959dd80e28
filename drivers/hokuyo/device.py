"""Hokuyo SCIP 2.0 driver over pyserial: one worker thread owns the port.

The protocol (handshake, time sync, streaming, recovery) is `ScipSession`'s; this module only
moves bytes: it opens the port, feeds the session what it reads with the host time, writes what
the session asks for, and publishes its scans. When the session gives up (`max_failures` in a
row) the port is closed and reopened; a vanished port (SerialException/OSError) is retried every
`retry_interval_s`. The runtime reads `latest_scan()` (never blocks) and `status()`.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from sli.drivers.base import DeviceStatus, Scan
from sli.drivers.hokuyo.session import (
    SILENT_AFTER_PERIODS,
    ScipOutput,
    ScipSession,
    SensorInfo,
)

RawTap = Callable[[str, int, bytes], None]  # ("rx" | "tx", host monotonic ns, bytes)

PORT_ERROR_KINDS = (
    "reconnects",  # port reopened after a failure or a vanished port
    "port_errors",  # SerialException / OSError on the port
    "tap_errors",  # the raw tap callback raised
)
READ_TIMEOUT_S = 0.02  # how often the session hears the time when nothing comes


class _PortLost(Exception):
    """The serial port failed (unplugged, removed, I/O error)."""


@dataclass(frozen=True)
class HokuyoStatus:
    port: str
    state: str  # "starting" | "disconnected" | "connecting" | "streaming" | "stopped"
    connected: bool  # port open and the sensor answering
    streaming: bool
    model: str
    scans: int  # scans published since start()
    scans_per_s: float  # over the last second
    last_scan_ns: int | None  # host stamp of the newest scan
    errors: dict[str, int] = field(default_factory=dict)
    detail: str = ""  # last fault, one line
    silent: bool = False  # streaming, but no scan for the last few scan periods


class HokuyoDevice:
    """A Hokuyo on `port`. `start()` launches the worker; `close()` stops the laser and it."""

    def __init__(
        self,
        port: str = "/dev/hokuyo",
        *,
        baudrate: int = 115200,
        cluster: int = 1,
        sync_round_trips: int = 8,
        max_failures: int = 3,
        retry_interval_s: float = 0.5,
        answer_timeout_s: float = 0.3,
        stall_timeout_s: float | None = None,
        raw_tap: RawTap | None = None,
        name: str = "hokuyo",
    ) -> None:
        self.port = port
        self.name = name
        self._baudrate = baudrate
        self._retry_interval_s = retry_interval_s
        self._raw_tap = raw_tap
        self._session = ScipSession(
            cluster=cluster,
            sync_round_trips=sync_round_trips,
            max_failures=max_failures,
            answer_timeout_s=answer_timeout_s,
            stall_timeout_s=stall_timeout_s,
        )
        self._serial: serial.Serial | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._scan_ready = threading.Condition(self._lock)
        self._latest: Scan | None = None
        self._state = "starting"
        self._detail = ""
        self._scans = 0
        self._recent: deque[int] = deque(maxlen=256)  # receipt times of recent scans
        self._counts = dict.fromkeys(PORT_ERROR_KINDS, 0)
        self._opened_once = False

    # --- public API -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the worker thread; returns at once (see `wait_streaming`)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-driver", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop streaming (QT) and release the port. Safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        with self._lock:
            self._state = "stopped"
            self._scan_ready.notify_all()

    def latest_scan(self) -> Scan | None:
        """The newest scan, stamped with host monotonic time of its step 0; never blocks."""
        return self._latest

    def wait_scan(self, timeout_s: float, newer_than_ns: int = 0) -> Scan | None:
        """Block until a scan stamped after `newer_than_ns` arrives (None on timeout)."""
        deadline = time.monotonic() + timeout_s
        with self._scan_ready:
            while self._latest is None or self._latest.stamp_ns <= newer_than_ns:
                left = deadline - time.monotonic()
                if left <= 0 or self._state == "stopped":
                    return None
                self._scan_ready.wait(left)
            return self._latest

    def wait_streaming(self, timeout_s: float) -> bool:
        """Block until the sensor streams (first scan of a session) or `timeout_s` passes."""
        deadline = time.monotonic() + timeout_s
        with self._scan_ready:
            while self._state != "streaming" or self._latest is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._state == "stopped":
                    return False
                self._scan_ready.wait(left)
            return True

    @property
    def info(self) -> SensorInfo | None:
        return self._session.info

    def status(self) -> HokuyoStatus:
        now = time.monotonic_ns()
        with self._lock:
            recent = sum(1 for t in self._recent if now - t <= 1_000_000_000)
            errors = {**self._session.errors(), **self._counts}
            info, latest = self._session.info, self._latest
            streaming = self._state == "streaming"
            return HokuyoStatus(
                port=self.port,
                state=self._state,
                connected=self._serial is not None,
                streaming=streaming,
                model=info.geometry.model if info else "",
                scans=self._scans,
                scans_per_s=float(recent),
                last_scan_ns=latest.stamp_ns if latest else None,
                errors=errors,
                detail=self._detail,
                silent=streaming and self._session.silent(now),
            )

    def device_status(self) -> DeviceStatus:
        """Link health in the shape `Robot.devices()` reports it: connected while it streams
        and is not silent (a few scan periods without a scan, long before the stall recovery
        starts), so that the robot stops for a sensor gone quiet within 100 ms at 40 Hz."""
        s = self.status()
        detail = f"{s.state}, {s.scans_per_s:.0f} scans/s"
        if s.silent:
            detail += f"; no scan for {SILENT_AFTER_PERIODS} scan periods"
        if s.detail:
            detail += f"; {s.detail}"
        return DeviceStatus(self.name, s.streaming and not s.silent, detail)

    # --- worker -----------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._open()
            except (serial.SerialException, OSError) as e:
                self._set_state("disconnected", f"cannot open {self.port}: {e}")
                self._stop.wait(self._retry_interval_s)
                continue
            lost = False
            try:
                self._pump()
            except _PortLost as e:
                lost = True
                self._count("port_errors")
                self._set_state("disconnected", f"port lost: {e}")
            finally:
                self._close_port(say_goodbye=not lost)
            if not self._stop.is_set():
                self._stop.wait(self._retry_interval_s)

    def _open(self) -> None:
        self._serial = serial.Serial(
            self.port,
            self._baudrate,
            timeout=READ_TIMEOUT_S,
            write_timeout=1.0,
            exclusive=True,
        )
        if self._opened_once:
            self._count("reconnects")
        self._opened_once = True

    def _pump(self) -> None:
        """Feed the session until it gives up or the driver stops."""
        with self._lock:
            out = self._session.open(time.monotonic_ns())
        self._apply(out)
        while not self._stop.is_set() and self._session.running:
            data, received = self._read()
            with self._lock:
                out = self._session.feed(data, received)
            self._apply(out, received)

    def _apply(self, out: ScipOutput, received_ns: int = 0) -> None:
        for data in out.writes:
            self._write(data)
        with self._scan_ready:
            for scan in out.scans:
                self._latest = scan
                self._scans += 1
                self._recent.append(received_ns)
            session = self._session
            if session.state == "streaming" and self._latest is not None:
                self._state, self._detail = "streaming", ""
            elif session.state != "streaming":
                self._state = "connecting"
                self._detail = session.detail or self._detail
            self._scan_ready.notify_all()

    def _close_port(self, say_goodbye: bool) -> None:
        port, self._serial = self._serial, None
        goodbye = self._session.close()
        if port is None:
            return
        with contextlib.suppress(serial.SerialException, OSError):
            if say_goodbye:
                port.write(goodbye)
                port.flush()
                self._tap("tx", goodbye)
        with contextlib.suppress(serial.SerialException, OSError):
            port.close()
        if not self._stop.is_set():
            with self._lock:
                self._state = "disconnected"

    # --- port I/O ---------------------------------------------------------------------------

    def _write(self, data: bytes) -> None:
        port = self._serial
        assert port is not None
        try:
            port.write(data)
        except (serial.SerialException, OSError) as e:
            raise _PortLost(str(e)) from e
        self._tap("tx", data)

    def _read(self) -> tuple[bytes, int]:
        """One read (up to the read timeout) and its host time."""
        port = self._serial
        assert port is not None
        try:
            data = port.read(port.in_waiting or 1)
        except (serial.SerialException, OSError) as e:
            raise _PortLost(str(e)) from e
        received = time.monotonic_ns()
        if data:
            self._tap("rx", data, received)
        return data, received

    def _tap(self, direction: str, data: bytes, stamp_ns: int | None = None) -> None:
        if self._raw_tap is None:
            return
        try:
            self._raw_tap(direction, time.monotonic_ns() if stamp_ns is None else stamp_ns, data)
        except Exception:  # a recorder bug must not take the laser down
            self._count("tap_errors")

    # --- bookkeeping ------------------------------------------------------------------------

    def _count(self, kind: str) -> None:
        with self._lock:
            self._counts[kind] += 1

    def _set_state(self, state: str, detail: str) -> None:
        with self._scan_ready:
            self._state = state
            if detail:
                self._detail = detail
            self._scan_ready.notify_all()
