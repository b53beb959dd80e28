"""Kobuki serial driver: one I/O thread owns the port, the loop thread only reads snapshots.

The thread opens the port (pyserial, 115200 8N1), does the start-up handshake (request extra →
hardware/firmware version and unique id; firmware major must be 1), then streams: every feedback
frame is host-stamped and folded into odometry and safety inputs, and the base-control command
is (re)sent every `send_period_s`, at once when it changes, and forced to zero when the user has
not commanded for `command_timeout_s` (the base has no watchdog of its own). A read or write
error, or no feedback for `feedback_timeout_s`, marks the link down; the thread then retries
every `reconnect_interval_s`, redoing the handshake, for as long as the driver lives.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import serial

from sli.drivers.base import DeviceStatus, Odometry, RobotError, SafetyInputs
from sli.drivers.kobuki.codec import (
    BaseControl,
    Extra,
    Feedback,
    FirmwareVersion,
    HardwareVersion,
    RequestExtra,
    Sequence,
    SoundSequence,
    SubPayload,
    UniqueId,
    encode_records,
)
from sli.drivers.kobuki.commands import base_control
from sli.drivers.kobuki.odometry import KobukiOdometry
from sli.drivers.kobuki.parser import FrameParser, feedback_parser
from sli.drivers.kobuki.readings import feedback_readings

log = logging.getLogger(__name__)

SUPPORTED_FIRMWARE_MAJOR = 1
STOP = BaseControl(0, 0)

RawTap = Callable[[str, int, bytes], None]
"""(direction "rx" | "tx", host stamp ns, bytes): every byte read from or written to the port."""


class KobukiError(RobotError):
    """The base could not be started; the message is one line for users."""


class FirmwareRefused(KobukiError):
    """The base runs a firmware whose protocol this driver does not speak."""


@dataclass(frozen=True)
class KobukiConfig:
    baudrate: int = 115200
    send_period_s: float = 0.02  # base control re-sent at 50 Hz (the base wants >= 20 Hz)
    command_timeout_s: float = 0.25  # zero velocity after this long without set_velocity
    feedback_timeout_s: float = 0.5  # no frame for this long = link lost
    reconnect_interval_s: float = 0.5
    handshake_timeout_s: float = 1.0
    extra_retry_s: float = 0.2  # re-send request extra until every answer came
    write_timeout_s: float = 0.1
    beep_sequence: Sequence = Sequence.BUTTON


@dataclass(frozen=True)
class DeviceInfo:
    hardware: HardwareVersion
    firmware: FirmwareVersion
    unique_id: UniqueId

    def __str__(self) -> str:
        return f"hardware {self.hardware}, firmware {self.firmware}, id {self.unique_id}"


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


@dataclass
class _Handshake:
    started: float
    last_request: float = 0.0
    frames: int = 0
    hardware: HardwareVersion | None = None
    firmware: FirmwareVersion | None = None
    unique_id: UniqueId | None = None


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
        self._parser: FrameParser[Feedback] = feedback_parser()
        self._odometry = KobukiOdometry()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._first_outcome = threading.Event()
        self._first_error: KobukiError | None = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._thread: threading.Thread | None = None
        self._ser: serial.Serial | None = None
        self._handshake: _Handshake | None = None
        self._next_attempt = 0.0
        self._last_frame_host = 0.0  # time.monotonic() of the newest frame on this connection
        # user side (written by the loop thread, read by the I/O thread)
        self._command: tuple[BaseControl, float] = (STOP, 0.0)
        self._outbox: deque[SubPayload] = deque()
        # device side (written by the I/O thread, read by anyone)
        self._connected = False
        self._detail = "not started"
        self._info: DeviceInfo | None = None
        self._feedback: Feedback | None = None
        self._odom: Odometry | None = None
        self._safety = SafetyInputs()
        self._last_frame_ns: int | None = None
        self._frames = 0
        self._recent: deque[float] = deque()  # arrival times of the last second's frames
        self._connects = 0
        self._commands_sent = 0
        self._sent: BaseControl | None = None
        self._next_send = 0.0
        self._timed_out = False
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
        assert self._info is not None
        return self._info

    def set_velocity(self, v: float, omega: float) -> None:
        """Command body velocity (m/s, rad/s). Non-finite values command a stop."""
        try:
            cmd = base_control(v, omega)
        except ValueError:
            cmd = STOP
        previous = self._command[0]
        self._command = (cmd, time.monotonic())
        if cmd != previous or self._timed_out:
            self._wake()

    def beep(self) -> None:
        self.send(SoundSequence(self.config.beep_sequence))

    def send(self, *records: SubPayload) -> None:
        """Queue commands (sound, GP output, gains …) for the next write; dropped while the
        link is down so that nothing stale plays after a reconnect."""
        if self._connected:
            self._outbox.extend(records)
            self._wake()

    def set_raw_tap(self, tap: RawTap | None) -> None:
        self._raw_tap = tap

    @property
    def connected(self) -> bool:
        return self._connected

    def feedback(self) -> Feedback | None:
        return self._feedback

    def odometry(self) -> Odometry | None:
        return self._odom

    def safety(self) -> SafetyInputs:
        return self._safety

    def info(self) -> DeviceInfo | None:
        return self._info

    def link(self) -> LinkStatus:
        with self._lock:
            age = None
            if self._last_frame_ns is not None:
                age = (time.monotonic_ns() - self._last_frame_ns) * 1e-9
            return LinkStatus(
                port=self.port,
                connected=self._connected,
                detail=self._detail,
                frames=self._frames,
                frames_per_s=self._frame_rate() if self._connected else 0.0,
                feedback_age_s=age,
                errors=self._parser.counters.as_dict(),
                connects=self._connects,
                commands_sent=self._commands_sent,
                command_timed_out=self._timed_out,
                info=self._info,
                tap_errors=self._tap_errors,
            )

    def device_status(self) -> DeviceStatus:
        return DeviceStatus("kobuki", self._connected, self._detail)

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
        self._parser.finish()  # bytes of an earlier connection are not continued
        now = time.monotonic()
        self._handshake = _Handshake(started=now)
        self._last_frame_host = now

    def _lose(self, error: KobukiError) -> None:
        """A connection attempt failed or the link broke: report it at once (the first failure
        ends start()), close the port and let the retry loop reconnect."""
        if self._detail != str(error) and self._first_outcome.is_set():
            log.warning("%s", error)  # a failure of start() is its caller's to report
        was_connected = self._connected
        with self._lock:
            self._connected = False
            self._detail = str(error)
        if not self._first_outcome.is_set():
            self._first_error = error
            self._first_outcome.set()
        self._outbox.clear()
        self._close_port()
        if was_connected:
            self._next_attempt = time.monotonic()  # try at once, then every interval

    def _service(self) -> None:
        assert self._ser is not None
        cfg = self.config
        now = time.monotonic()
        hs = self._handshake
        if hs is not None:
            if now - hs.last_request >= cfg.extra_retry_s:
                flags = Extra.HARDWARE_VERSION | Extra.FIRMWARE_VERSION | Extra.UNIQUE_ID
                self._write(encode_records(RequestExtra(int(flags))))
                hs.last_request = now
            retry_at = hs.last_request + cfg.extra_retry_s
            deadline = min(hs.started + cfg.handshake_timeout_s, retry_at)
        else:
            deadline = min(self._last_frame_host + cfg.feedback_timeout_s, self._next_send)
            cmd, at = self._command
            if cmd != STOP and not self._timed_out:
                deadline = min(deadline, at + cfg.command_timeout_s)
        fd = self._ser.fileno()
        ready, _, _ = select.select([fd, self._wake_r], [], [], max(0.0, deadline - now))
        if self._wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(self._wake_r, 256)
        if fd in ready:
            data = self._ser.read(max(1, self._ser.in_waiting))
            stamp = time.monotonic_ns()
            self._tap("rx", stamp, data)
            frames = self._parser.feed(data, stamp)
            if frames:
                self._last_frame_host = time.monotonic()
                for fb in frames:
                    if self._ser is None:
                        break  # the handshake refused the device
                    self._on_feedback(fb)
        if self._stop.is_set() or self._ser is None:
            return
        now = time.monotonic()
        if self._handshake is not None:
            if now - self._handshake.started >= cfg.handshake_timeout_s:
                got = "no feedback" if self._handshake.frames == 0 else "no version answer"
                self._lose(
                    KobukiError(
                        f"Kobuki on {self.port}: {got} within {cfg.handshake_timeout_s:.1f} s"
                        " (is the base switched on?)"
                    )
                )
            return
        if now - self._last_frame_host > cfg.feedback_timeout_s:
            age = now - self._last_frame_host
            self._lose(KobukiError(f"no feedback from {self.port} for {age:.2f} s"))
            return
        self._send_command(now)

    def _send_command(self, now: float) -> None:
        cmd, at = self._command
        timed_out = now - at > self.config.command_timeout_s
        if timed_out:
            cmd = STOP
        # Set before the write: whoever sees the stop on the wire also sees why.
        self._timed_out = timed_out
        if cmd != self._sent or self._outbox or now >= self._next_send:
            extras = []
            while self._outbox:
                extras.append(self._outbox.popleft())
            self._write(encode_records(cmd, *extras))
            self._sent = cmd
            self._next_send = now + self.config.send_period_s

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

    def _on_feedback(self, fb: Feedback) -> None:
        hs = self._handshake
        if hs is not None:
            hs.frames += 1
            hs.hardware = fb.hardware_version or hs.hardware
            hs.firmware = fb.firmware_version or hs.firmware
            hs.unique_id = fb.unique_id or hs.unique_id
            if hs.firmware is not None and hs.firmware.major != SUPPORTED_FIRMWARE_MAJOR:
                self._lose(
                    FirmwareRefused(
                        f"Kobuki on {self.port} runs firmware {hs.firmware}; this driver"
                        f" speaks major version {SUPPORTED_FIRMWARE_MAJOR} only"
                    )
                )
                return
            if not (hs.hardware and hs.firmware and hs.unique_id):
                return
            self._on_connected(DeviceInfo(hs.hardware, hs.firmware, hs.unique_id))
        with self._lock:
            self._feedback = fb
            self._last_frame_ns = fb.stamp_ns
            self._frames += 1
            now = time.monotonic()
            self._recent.append(now)
            while now - self._recent[0] > 1.0:
                self._recent.popleft()
            readings = feedback_readings(self._odometry, fb)
            if readings is not None:
                self._odom, self._safety = readings

    def _frame_rate(self) -> float:
        recent = self._recent
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)

    def _on_connected(self, info: DeviceInfo) -> None:
        self._handshake = None
        self._command = (STOP, 0.0)  # a command from before the loss is not resumed
        self._outbox.clear()
        self._sent = None
        self._next_send = 0.0
        if self._info is not None and self._info.unique_id == info.unique_id:
            self._odometry.resume()  # the same base: its counters ran on meanwhile
        else:
            self._odometry.rebaseline()
        with self._lock:
            self._info = info
            self._connected = True
            self._detail = f"connected: {info}"
            self._connects += 1
            self._recent.clear()
        log.info("Kobuki on %s: %s", self.port, info)
        self._first_outcome.set()

    def _close_port(self) -> None:
        self._handshake = None
        with self._lock:
            self._connected = False
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _shutdown(self) -> None:
        if self._ser is not None and self._connected:
            try:
                self._write(encode_records(STOP))
                self._ser.flush()
            except (serial.SerialException, OSError):
                pass
        self._close_port()
        with self._lock:
            self._detail = "closed"
