"""Kobuki serial driver: one I/O thread owns the port, the loop thread only reads snapshots.

The protocol (handshake, odometry, command schedule, timeouts) is `KobukiSession`'s; this module
only moves bytes. The thread opens the port (pyserial, 115200 8N1), feeds the session every read
with its host stamp, writes what it asks for, and waits on the port, a wake-up pipe and the
session's next deadline. A read or write error, or a session that lost the link, closes the
port; the thread then retries every `reconnect_interval_s`, for as long as the driver lives.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from sli.drivers.base import DeviceStatus, Odometry, RobotError, SafetyInputs
from sli.drivers.kobuki.codec import Feedback, SoundSequence, SubPayload
from sli.drivers.kobuki.commands import base_control
from sli.drivers.kobuki.session import (
    STOP,
    DeviceInfo,
    KobukiConfig,
    KobukiOutput,
    KobukiSession,
)

log = logging.getLogger(__name__)

IDLE_WAIT_S = 0.02  # the longest wait on the port when the session has nothing to time

RawTap = Callable[[str, int, bytes], None]
"""(direction "rx" | "tx", host stamp ns, bytes): every byte read from or written to the port."""


class KobukiError(RobotError):
    """The base could not be started; the message is one line for users."""


class FirmwareRefused(KobukiError):
    """The base runs a firmware whose protocol this driver does not speak."""


@dataclass(frozen=True)
class LinkStatus:
    """Health of the link to the base, for telemetry and the supervisor."""

    port: str
    connected: bool
    detail: str  # why not connected, or the device description when connected
    frames: int  # accepted feedback frames since the driver started
    frames_per_s: float  # over the last second; 0 when disconnected
    feedback_age_s: float | None  # since the newest frame; None before the first
    errors: dict[str, int]  # parser counters, cumulative over reconnects
    connects: int  # successful handshakes
    commands_sent: int  # command frames written
    command_timed_out: bool  # the base is held at zero because the user went quiet
    info: DeviceInfo | None = None
    tap_errors: int = 0


class KobukiDriver:
    """The Kobuki base on `port`. `start()` blocks until the first handshake succeeds (or raises
    KobukiError / FirmwareRefused); afterwards the link survives unplugging."""

    def __init__(
        self,
        port: str = "/dev/kobuki",
        config: KobukiConfig | None = None,
        raw_tap: RawTap | None = None,
    ) -> None:
        self.port = port
        self.config = config or KobukiConfig()
        self._raw_tap = raw_tap
        self._session = KobukiSession(self.config, port)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._first_outcome = threading.Event()
        self._first_error: KobukiError | None = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._thread: threading.Thread | None = None
        self._ser: serial.Serial | None = None
        self._next_attempt = 0.0
        self._detail = "not started"
        self._commands_sent = 0
        self._tap_errors = 0
        self._closed = False

    # ------------------------------------------------------------------ user API

    def start(self, timeout_s: float | None = None) -> DeviceInfo:
        """Open the port and wait for the first handshake; raises KobukiError if it fails."""
        if self._thread is not None:
            raise KobukiError("Kobuki driver already started")
        self._thread = threading.Thread(target=self._run, name="kobuki-io", daemon=True)
        self._thread.start()
        wait = timeout_s or (self.config.handshake_timeout_s + 1.0)
        if not self._first_outcome.wait(wait):
            self._first_error = KobukiError(f"Kobuki on {self.port}: no answer in {wait:.1f} s")
        if self._first_error is not None:
            self.close()
            raise self._first_error
        info = self._session.info
        assert info is not None
        return info

    def set_velocity(self, v: float, omega: float) -> None:
        """Command body velocity (m/s, rad/s). Non-finite values command a stop."""
        try:
            cmd = base_control(v, omega)
        except ValueError:
            cmd = STOP
        if self._session.set_command(cmd, time.monotonic_ns()):
            self._wake()

    def beep(self) -> None:
        self.send(SoundSequence(self.config.beep_sequence))

    def send(self, *records: SubPayload) -> None:
        """Queue commands (sound, GP output, gains …) for the next write; dropped while the
        link is down so that nothing stale plays after a reconnect."""
        if self._session.connected:
            self._session.outbox.extend(records)
            self._wake()

    def set_raw_tap(self, tap: RawTap | None) -> None:
        self._raw_tap = tap

    @property
    def connected(self) -> bool:
        return self._session.connected

    def feedback(self) -> Feedback | None:
        return self._session.feedback

    def odometry(self) -> Odometry | None:
        return self._session.odometry

    def safety(self) -> SafetyInputs:
        return self._session.safety

    def info(self) -> DeviceInfo | None:
        return self._session.info

    def link(self) -> LinkStatus:
        with self._lock:
            s = self._session
            age = None
            if s.last_frame_ns is not None:
                age = (time.monotonic_ns() - s.last_frame_ns) * 1e-9
            return LinkStatus(
                port=self.port,
                connected=s.connected,
                detail=self._detail,
                frames=s.frames,
                frames_per_s=s.frame_rate() if s.connected else 0.0,
                feedback_age_s=age,
                errors=s.parser.counters.as_dict(),
                connects=s.connects,
                commands_sent=self._commands_sent,
                command_timed_out=s.command_timed_out,
                info=s.info,
                tap_errors=self._tap_errors,
            )

    def device_status(self) -> DeviceStatus:
        return DeviceStatus("kobuki", self._session.connected, self._detail)

    def close(self) -> None:
        """Stop the base, release the port and end the I/O thread. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        os.close(self._wake_r)
        os.close(self._wake_w)
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> KobukiDriver:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ I/O thread

    def _wake(self) -> None:
        if self._wake_w < 0:  # closed: the descriptor number may belong to another file now
            return
        with contextlib.suppress(OSError):  # already signalled, or closing
            os.write(self._wake_w, b"x")

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._ser is None:
                    delay = self._next_attempt - time.monotonic()
                    if delay > 0:
                        self._stop.wait(delay)
                        continue
                    self._next_attempt = time.monotonic() + self.config.reconnect_interval_s
                    self._open()
                    continue
                try:
                    self._service()
                except (serial.SerialException, OSError) as e:
                    self._lose(KobukiError(f"link error on {self.port}: {e}"))
        finally:
            self._shutdown()

    def _open(self) -> None:
        try:
            self._ser = serial.Serial(
                self.port,
                self.config.baudrate,
                timeout=0,
                write_timeout=self.config.write_timeout_s,
                exclusive=True,
            )
        except (serial.SerialException, OSError, ValueError) as e:
            self._lose(KobukiError(f"cannot open Kobuki port {self.port}: {e}"))
            return
        with self._lock:
            previous = self._detail
            out = self._session.open(time.monotonic_ns())
            self._detail = _detail_after(out, previous)
        try:
            self._apply(out, previous_detail=previous)
        except (serial.SerialException, OSError) as e:
            self._lose(KobukiError(f"link error on {self.port}: {e}"))

    def _service(self) -> None:
        assert self._ser is not None
        fd = self._ser.fileno()
        deadline = self._session.deadline_ns()
        wait_s = IDLE_WAIT_S if deadline is None else (deadline - time.monotonic_ns()) * 1e-9
        wait_s = max(0.0, wait_s)
        ready, _, _ = select.select([fd, self._wake_r], [], [], wait_s)
        if self._wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(self._wake_r, 256)
        data = b""
        if fd in ready:
            data = self._ser.read(max(1, self._ser.in_waiting))
        stamp = time.monotonic_ns()
        if data:
            self._tap("rx", stamp, data)
        if self._stop.is_set():
            return
        # The detail changes under the same lock as the session's `connected`, so that link()
        # never pairs a lost link with the detail of the connection it lost.
        with self._lock:
            was_connected, previous = self._session.connected, self._detail
            out = self._session.feed(data, stamp)
            self._detail = _detail_after(out, previous)
        self._apply(out, was_connected, previous)

    def _apply(
        self, out: KobukiOutput, was_connected: bool = False, previous_detail: str = ""
    ) -> None:
        """Write what the session asked for; act on its events (whose detail is set already).
        A session that gave up on the link has said its last words (a stop) already: those are
        written if the port still takes them, and the port is closed."""
        ended = next((e for e in out.events if e.kind in ("lost", "refused")), None)
        for frame in out.writes:
            if ended is None:
                self._write(frame)
            else:
                with contextlib.suppress(serial.SerialException, OSError):
                    self._write(frame)
        for event in out.events:
            if event.kind == "connected":
                log.info("Kobuki on %s: %s", self.port, event.detail)
                self._first_outcome.set()
        if ended is not None:
            error = FirmwareRefused if ended.kind == "refused" else KobukiError
            self._lose(error(ended.detail), was_connected, previous_detail)

    def _lose(
        self, error: KobukiError, was_connected: bool | None = None, previous_detail: str = ""
    ) -> None:
        """A connection attempt failed or the link broke: report it at once (the first failure
        ends start()), close the port and let the retry loop reconnect. `previous_detail`: the
        detail before the failure, when the caller has set it already."""
        if (previous_detail or self._detail) != str(error) and self._first_outcome.is_set():
            log.warning("%s", error)  # a failure of start() is its caller's to report
        if was_connected is None:
            was_connected = self._session.connected
        with self._lock:
            self._detail = str(error)
            self._session.close()
        if not self._first_outcome.is_set():
            self._first_error = error
            self._first_outcome.set()
        self._close_port()
        if was_connected:
            self._next_attempt = time.monotonic()  # try at once, then every interval

    def _write(self, frame: bytes) -> None:
        assert self._ser is not None
        self._ser.write(frame)
        self._tap("tx", time.monotonic_ns(), frame)
        self._commands_sent += 1

    def _tap(self, direction: str, stamp_ns: int, data: bytes) -> None:
        tap = self._raw_tap
        if tap is None:
            return
        try:
            tap(direction, stamp_ns, data)
        except Exception:  # a recorder's failure must not take the base down
            self._tap_errors += 1
            if self._tap_errors == 1:
                log.exception("Kobuki raw tap failed (further failures are only counted)")

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _shutdown(self) -> None:
        with self._lock:
            goodbye = self._session.close()
        if self._ser is not None and goodbye:
            try:
                self._write(goodbye)
                self._ser.flush()
            except (serial.SerialException, OSError):
                pass
        self._close_port()
        with self._lock:
            self._detail = "closed"


def _detail_after(out: KobukiOutput, detail: str) -> str:
    """The link's detail once the session's events are applied."""
    for event in out.events:
        if event.kind == "connected":
            detail = f"connected: {event.detail}"
        elif event.kind in ("lost", "refused"):
            detail = event.detail
    return detail
