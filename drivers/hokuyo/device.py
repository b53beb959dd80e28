"""Hokuyo SCIP 2.0 driver over pyserial: one worker thread owns the port.

Cycle: open → handshake (QT, and out of SCIP 1.1 / time-adjust mode / a leftover stream) →
VV/PP/II (geometry from PP) → time sync (TM0, TM1 round trips, TM2) → MD streaming. Faults
while streaming (checksum or layout errors, error statuses, no scan within the stall timeout)
send QT, drain until quiet and set up again; after `max_failures` consecutive failures the port
is closed and reopened. A vanished port (SerialException/OSError) is retried every
`retry_interval_s`. The runtime reads `latest_scan()` (never blocks) and `status()`.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import serial

from sli.drivers.base import DeviceStatus, Scan
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import ERROR_KINDS, Reply, ReplyParser
from sli.drivers.hokuyo.scip import LF, ScanRequest, ScipError, status_meaning
from sli.drivers.hokuyo.timesync import (
    RoundTrip,
    ScanClock,
    Unwrapper24,
    offset_from_round_trips,
)

RawTap = Callable[[str, int, bytes], None]  # ("rx" | "tx", host monotonic ns, bytes)

DEVICE_ERROR_KINDS = (
    "timeouts",  # a command got no answer in time
    "device_errors",  # the sensor answered with an error status
    "unexpected_replies",  # a well-formed reply nobody asked for
    "stalls",  # streaming, but no scan within the stall timeout
    "recoveries",  # QT + drain + set up again
    "reconnects",  # port reopened after a failure or a vanished port
    "port_errors",  # SerialException / OSError on the port
    "tap_errors",  # the raw tap callback raised
)


class _PortLost(Exception):
    """The serial port failed (unplugged, removed, I/O error)."""


class _Fault(Exception):
    """The sensor misbehaved; recover with QT + drain, count towards a reconnect."""

    def __init__(self, detail: str, scans: int = 0) -> None:
        super().__init__(detail)
        self.scans = scans  # scans received since the last set-up (0 = consecutive failure)


@dataclass(frozen=True)
class SensorInfo:
    """What the sensor said about itself in the last handshake."""

    version: dict[str, str]  # VV
    parameters: dict[str, str]  # PP
    state: dict[str, str]  # II
    geometry: ScanGeometry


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
        self._cluster = cluster
        self._sync_round_trips = sync_round_trips
        self._max_failures = max(max_failures, 1)
        self._retry_interval_s = retry_interval_s
        self._answer_timeout_s = answer_timeout_s
        self._stall_timeout_s = stall_timeout_s
        self._raw_tap = raw_tap
        self._read_timeout_s = 0.02
        self._parser = ReplyParser()
        self._serial: serial.Serial | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._scan_ready = threading.Condition(self._lock)
        self._latest: Scan | None = None
        self._info: SensorInfo | None = None
        self._state = "starting"
        self._detail = ""
        self._scans = 0
        self._recent: deque[int] = deque(maxlen=256)  # receipt times of recent scans
        self._counts = dict.fromkeys(DEVICE_ERROR_KINDS, 0)
        self._opened_once = False
        self._rx_bytes = 0
        self._backlog: list[Reply] = []  # replies read along with a command's answer
        self._backlog_ns = 0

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
        return self._info

    def status(self) -> HokuyoStatus:
        now = time.monotonic_ns()
        with self._lock:
            recent = sum(1 for t in self._recent if now - t <= 1_000_000_000)
            errors = {kind: self._parser.errors[kind] for kind in ERROR_KINDS}
            errors["garbage_bytes"] = self._parser.garbage_bytes
            errors.update(self._counts)
            info, latest = self._info, self._latest
            return HokuyoStatus(
                port=self.port,
                state=self._state,
                connected=self._serial is not None,
                streaming=self._state == "streaming",
                model=info.geometry.model if info else "",
                scans=self._scans,
                scans_per_s=float(recent),
                last_scan_ns=latest.stamp_ns if latest else None,
                errors=errors,
                detail=self._detail,
            )

    def device_status(self) -> DeviceStatus:
        """Link health in the shape `Robot.devices()` reports it."""
        s = self.status()
        detail = f"{s.state}, {s.scans_per_s:.0f} scans/s"
        if s.detail:
            detail += f"; {s.detail}"
        return DeviceStatus(self.name, s.streaming, detail)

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
                self._session()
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
            timeout=self._read_timeout_s,
            write_timeout=1.0,
            exclusive=True,
        )
        if self._opened_once:
            self._count("reconnects")
        self._opened_once = True
        self._parser.reset()
        self._backlog = []
        self._set_state("connecting", "")

    def _close_port(self, say_goodbye: bool) -> None:
        port, self._serial = self._serial, None
        if port is None:
            return
        with contextlib.suppress(serial.SerialException, OSError):
            if say_goodbye:  # leave the sensor idle with its laser off
                port.write(b"QT" + LF)
                port.flush()
                self._tap("tx", b"QT" + LF)
        with contextlib.suppress(serial.SerialException, OSError):
            port.close()
        if not self._stop.is_set():
            with self._lock:
                self._state = "disconnected"

    def _session(self) -> None:
        """Set up and stream on an open port until stopped or `max_failures` in a row."""
        failures = 0
        while not self._stop.is_set():
            try:
                request, clock, geometry = self._set_up()
                self._stream(request, clock, geometry)
                return
            except _Fault as fault:
                failures = 1 if fault.scans else failures + 1
                self._set_state("connecting", str(fault))
                if failures >= self._max_failures:
                    return
                self._count("recoveries")
                self._stop_and_drain()

    # --- set-up -----------------------------------------------------------------------------

    def _set_up(self) -> tuple[ScanRequest, ScanClock, ScanGeometry]:
        self._handshake()
        info = self._identify()
        clock = self._sync_time(info.geometry)
        g = info.geometry
        request = ScanRequest("MD", g.amin, g.amax, self._cluster, 0, 0)
        self._expect(request.command(), ("00",))
        return request, clock, g

    def _handshake(self) -> None:
        """QT until the sensor answers `00` in SCIP 2.0, curing the known bad start states."""
        for _ in range(5):
            if self._stop.is_set():
                raise _Fault("stopping")
            rx_before = self._rx_bytes
            qt, _, others = self._transact(b"QT")
            if others or (qt is None and self._rx_bytes > rx_before):
                self._stop_and_drain()  # a stream was running, or junk: start clean
                continue
            if qt is None:
                continue
            if qt.status == "00":
                return
            if qt.status == "0E":  # stuck in time-adjust mode
                self._transact(b"TM2")
            elif len(qt.status) == 1:  # SCIP 1.1 (URG-04LX power-up)
                self._transact(b"SCIP2.0")
            else:
                self._count("device_errors")
        raise _Fault("no SCIP 2.0 answer to QT")

    def _identify(self) -> SensorInfo:
        version = self._expect(b"VV", ("00",)).parameters or {}
        parameters = self._expect(b"PP", ("00",)).parameters or {}
        state = self._expect(b"II", ("00",)).parameters or {}
        try:
            geometry = ScanGeometry.from_pp(parameters)
        except ScipError as e:
            raise _Fault(str(e)) from e
        info = SensorInfo(version, parameters, state, geometry)
        self._info = info
        return info

    def _sync_time(self, geometry: ScanGeometry) -> ScanClock:
        unwrapper = Unwrapper24()
        self._expect(b"TM0", ("00", "02"))
        trips: list[RoundTrip] = []
        for _ in range(self._sync_round_trips):
            sent = time.monotonic_ns()
            reply, received, _ = self._transact(b"TM1")
            if reply is not None and reply.status == "00" and reply.timestamp is not None:
                trips.append(RoundTrip(sent, received, unwrapper.unwrap(reply.timestamp)))
        self._expect(b"TM2", ("00", "03"))
        if len(trips) < max(1, self._sync_round_trips // 2):
            raise _Fault(f"time sync: {len(trips)} of {self._sync_round_trips} TM1 answers")
        window = max(5, round(1.0 / geometry.scan_period_s))
        return ScanClock(offset_from_round_trips(trips), unwrapper, window)

    # --- streaming --------------------------------------------------------------------------

    def _stream(self, request: ScanRequest, clock: ScanClock, geometry: ScanGeometry) -> None:
        angles = geometry.angles(request.start, request.n_values, request.cluster)
        stall_ns = int(1e9 * (self._stall_timeout_s or max(0.25, 5 * geometry.scan_period_s)))
        last_scan = time.monotonic_ns()
        scans = 0
        while not self._stop.is_set():
            errors_before = self._parser.error_total()
            replies, received = self._read()
            for reply in replies:
                if reply.command == request.code and reply.status == "99" and reply.scan:
                    self._publish(reply, clock, geometry, angles, received)
                    last_scan, scans = received, scans + 1
                elif reply.command == request.code and reply.status in ("00", "98"):
                    continue  # the ack, or "resumed after an error"
                elif reply.command == request.code:
                    self._count("device_errors")
                    meaning = status_meaning(reply.command, reply.status)
                    raise _Fault(f"MD status {reply.status}: {meaning}", scans)
                else:
                    self._count("unexpected_replies")
            if self._parser.error_total() > errors_before:
                raise _Fault("checksum or layout error in the scan stream", scans)
            if received - last_scan > stall_ns:
                self._count("stalls")
                raise _Fault(f"no scan for {(received - last_scan) / 1e9:.2f} s", scans)

    def _publish(
        self,
        reply: Reply,
        clock: ScanClock,
        geometry: ScanGeometry,
        angles: np.ndarray,
        received: int,
    ) -> None:
        assert reply.timestamp is not None
        scan = Scan(
            ranges=geometry.ranges_m(reply.values()),
            angles=angles,
            stamp_ns=clock.stamp(reply.timestamp, received),
            range_min=geometry.range_min_m,
            range_max=geometry.range_max_m,
        )
        with self._scan_ready:
            self._latest = scan
            self._scans += 1
            self._recent.append(received)
            if self._state != "streaming":
                self._state, self._detail = "streaming", ""
            self._scan_ready.notify_all()

    # --- port I/O ---------------------------------------------------------------------------

    def _write(self, command: bytes) -> None:
        data = command + LF
        port = self._serial
        assert port is not None
        try:
            port.write(data)
        except (serial.SerialException, OSError) as e:
            raise _PortLost(str(e)) from e
        self._tap("tx", data)

    def _read(self) -> tuple[list[Reply], int]:
        """One read (up to the read timeout); the replies it completed and its host time."""
        if self._backlog:
            replies, self._backlog = self._backlog, []
            return replies, self._backlog_ns
        port = self._serial
        assert port is not None
        try:
            data = port.read(port.in_waiting or 1)
        except (serial.SerialException, OSError) as e:
            raise _PortLost(str(e)) from e
        received = time.monotonic_ns()
        if not data:
            return [], received
        self._rx_bytes += len(data)
        self._tap("rx", data, received)
        return self._parser.feed(data), received

    def _transact(self, command: bytes) -> tuple[Reply | None, int, list[Reply]]:
        """Send a command; return its reply (matched by echo), the reply's receipt time and
        the other replies that came first. The reply is None after the answer timeout."""
        self._write(command)
        deadline = time.monotonic_ns() + int(self._answer_timeout_s * 1e9)
        others: list[Reply] = []
        now = time.monotonic_ns()
        while now < deadline and not self._stop.is_set():
            replies, now = self._read()
            for i, reply in enumerate(replies):
                if reply.echo == command:
                    others.extend(replies[:i])
                    self._backlog, self._backlog_ns = replies[i + 1 :], now
                    return reply, now, others
            others.extend(replies)
        self._count("timeouts")
        return None, now, others

    def _expect(self, command: bytes, ok: tuple[str, ...]) -> Reply:
        reply, _, _ = self._transact(command)
        name = command.decode("ascii")
        if reply is None:
            raise _Fault(f"no answer to {name}")
        if reply.status not in ok:
            self._count("device_errors")
            meaning = status_meaning(reply.command, reply.status)
            raise _Fault(f"{name} answered {reply.status}: {meaning}")
        return reply

    def _stop_and_drain(self) -> None:
        """QT, then read and discard until the line has been quiet for a while. QT again every
        half second while data keeps coming (an earlier QT may have been lost)."""
        info = self._info
        quiet_ns = int(1e9 * (max(0.1, 2.5 * info.geometry.scan_period_s) if info else 0.25))
        port = self._serial
        assert port is not None
        self._write(b"QT")
        start = last = last_qt = time.monotonic_ns()
        while not self._stop.is_set():
            try:
                data = port.read(port.in_waiting or 1)
            except (serial.SerialException, OSError) as e:
                raise _PortLost(str(e)) from e
            now = time.monotonic_ns()
            if data:
                self._tap("rx", data, now)
                last = now
            elif now - last >= quiet_ns:
                break
            if now - start > 3_000_000_000:
                raise _Fault("the sensor does not stop sending")
            if now - last_qt > 500_000_000:
                self._write(b"QT")
                last_qt = now
        self._parser.reset()
        self._backlog = []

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
