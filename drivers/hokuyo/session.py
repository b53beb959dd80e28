"""The SCIP 2.0 protocol as a state machine over bytes and host time (sans-IO).

`ScipSession` owns no port, thread or clock: a transport hands it what it read and when
(`feed(data, now_ns)`), and gets back the scans, events and bytes to write (`ScipOutput`).

Two ways to run it:

- Active (`open(now_ns)` on a freshly opened port; the pyserial driver, in-process tests): the
  session runs the whole cycle. QT until the sensor answers in SCIP 2.0 (curing SCIP 1.1,
  time-adjust mode and a leftover stream) → VV/PP/II (geometry from PP) → time sync (TM0, TM1
  round trips, TM2) → MD streaming. A fault while streaming (checksum or layout errors, an error
  status, a reply that does not answer the request, no scan within the stall timeout) sends QT,
  drains until quiet and sets up again; after `max_failures` in a row the session gives up and
  the transport reopens the port. Feed it at least every few tens of ms (`b""` when nothing came)
  so that its timeouts run.
- Passive (never opened; the replay of a recording): the transport hands it both directions,
  `sent(data, stamp)` for what the host wrote and `feed(data, stamp)` for what it read, and the
  session follows the exchange the driver had and publishes the scans it published.

Both ways share one reading of the exchange: every command resets the reply parser (a command
starts a new exchange); PP gives the geometry; the TM1 round trips between TM0 and TM2 give the
clock; an MD/MS command starts a stream and QT ends it; a scan reply counts only while a stream
runs and only when its echo answers that stream's request (same steps, cluster and interval; a
count that fits).
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field

import numpy as np

from sli.drivers.base import Scan
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import ERROR_KINDS, Reply, ReplyParser
from sli.drivers.hokuyo.scip import LF, ScanRequest, ScipError, status_meaning
from sli.drivers.hokuyo.timesync import (
    RoundTrip,
    ScanClock,
    Unwrapper24,
    offset_from_round_trips,
)

SESSION_ERROR_KINDS = (
    "timeouts",  # a command got no answer in time
    "device_errors",  # the sensor answered with an error status
    "unexpected_replies",  # a well-formed reply nobody asked for
    "mismatched_replies",  # a scan reply whose echo does not answer the running request
    "stalls",  # streaming, but no scan within the stall timeout
    "recoveries",  # QT + drain + set up again
)
GOODBYE = b"QT" + LF  # leaves the sensor idle with its laser off

MAX_HANDSHAKE_TRIES = 5
DRAIN_QT_INTERVAL_NS = 500_000_000  # QT again while data keeps coming (one may have been lost)
DRAIN_LIMIT_NS = 3_000_000_000  # a sensor that talks on for longer than this will not stop
# Scans missed in a row before a streaming sensor counts as silent: 75 ms at the UTM-30LX's 40 Hz,
# so that the robot is stopped within 100 ms; 0.3 s at the URG-04LX's 10 Hz, whose scans are
# already 0.1 s old when they arrive. Two missed scans leave room for a late read.
SILENT_AFTER_PERIODS = 3

# What a scan reply was to the session: published, dropped as not answering the request, or
# dropped for want of geometry or clock (a recording that starts mid-stream); else "other".
SCAN, MISMATCH, UNUSABLE, OTHER = "scan", "mismatch", "unusable", "other"


@dataclass(frozen=True)
class SensorInfo:
    """What the sensor said about itself in the last handshake."""

    version: dict[str, str]  # VV
    parameters: dict[str, str]  # PP
    state: dict[str, str]  # II
    geometry: ScanGeometry


@dataclass(frozen=True)
class ScipEvent:
    """`kind`: "fault" (set up again; `detail` says why), "streaming" (the first scan after a
    set-up), "gave_up" (`max_failures` in a row: reopen the port)."""

    kind: str
    detail: str = ""


@dataclass
class ScipOutput:
    writes: list[bytes] = field(default_factory=list)  # to the sensor, in order
    scans: list[Scan] = field(default_factory=list)
    events: list[ScipEvent] = field(default_factory=list)


@dataclass(frozen=True)
class _Read:
    """One input as the set-up procedure sees it."""

    replies: list[tuple[Reply, str]]  # with what each was to the session (SCAN, …)
    now_ns: int
    n_bytes: int
    parse_errors: int  # broken replies in these bytes


class _Fault(Exception):
    """The sensor misbehaved; recover with QT + drain, count towards giving up."""

    def __init__(self, detail: str, scans: int = 0) -> None:
        super().__init__(detail)
        self.scans = scans  # scans received since the last set-up (0 = consecutive failure)


def answers(request: ScanRequest, echo: ScanRequest) -> bool:
    """Does a scan reply with `echo` answer `request`? An MD/MS echo carries the scans still
    to come where the command had the number asked for (0 = endless, and stays 0)."""
    same = (echo.code, echo.start, echo.end, echo.cluster, echo.interval) == (
        request.code,
        request.start,
        request.end,
        request.cluster,
        request.interval,
    )
    count_fits = echo.count == 0 if request.count == 0 else echo.count < request.count
    return same and (request.code[0] == "G" or count_fits)


class ScipSession:
    def __init__(
        self,
        *,
        cluster: int = 1,
        sync_round_trips: int = 8,
        max_failures: int = 3,
        answer_timeout_s: float = 0.3,
        stall_timeout_s: float | None = None,
    ) -> None:
        self._cluster = cluster
        self._sync_round_trips = sync_round_trips
        self._max_failures = max(max_failures, 1)
        self._answer_timeout_ns = int(answer_timeout_s * 1e9)
        self._stall_timeout_s = stall_timeout_s
        self.parser = ReplyParser()
        self.counts = dict.fromkeys(SESSION_ERROR_KINDS, 0)
        self.info: SensorInfo | None = None
        self.state = "idle"  # "idle" | "connecting" | "streaming" | "gave_up"
        self.detail = ""  # the last fault, one line
        self.rx_bytes = 0
        self.last_scan_received_ns: int | None = None  # host time the newest scan was read
        # the exchange as read from both directions (active and passive alike)
        self.geometry: ScanGeometry | None = None
        self.parameters: dict[str, str] = {}
        self._geometry_error = ""
        self.stream: ScanRequest | None = None  # the request of the running scan stream
        self._trips: list[RoundTrip] | None = None
        self._unwrapper = Unwrapper24()
        self._tm1_sent: int | None = None
        self._clock: ScanClock | None = None
        self._angles: dict[tuple[int, int, int], np.ndarray] = {}
        self._tx_partial = b""
        # the active procedure
        self._procedure: Generator[None, _Read, None] | None = None
        self._out = ScipOutput()
        self._now = 0
        self._draining = False
        self._backlog: list[tuple[Reply, str]] = []  # replies read along with an answer
        self._backlog_ns = 0

    # --- inputs -----------------------------------------------------------------------------

    def open(self, now_ns: int) -> ScipOutput:
        """A port was (re)opened: forget what was in flight and start the set-up."""
        self.parser.reset()
        self._backlog, self._draining = [], False
        self._tx_partial = b""
        self.state, self.detail = "connecting", ""
        self._out, self._now = ScipOutput(), now_ns
        self._procedure = self._run()
        next(self._procedure)
        return self._out

    def feed(self, data: bytes, now_ns: int) -> ScipOutput:
        """Bytes read from the sensor at host time `now_ns` (b"" when a read timed out)."""
        self._out, self._now = ScipOutput(), now_ns
        self.rx_bytes += len(data)
        replies: list[tuple[Reply, str]] = []
        errors_before = self.parser.error_total()
        if data and not self._draining:
            replies = [(reply, self._on_reply(reply, now_ns)) for reply in self.parser.feed(data)]
        if self._procedure is not None:
            read = _Read(replies, now_ns, len(data), self.parser.error_total() - errors_before)
            self._resume(read)
        return self._out

    def sent(self, data: bytes, now_ns: int) -> None:
        """Passive: bytes the host wrote to the sensor at `now_ns`."""
        lines = (self._tx_partial + data).split(LF)
        self._tx_partial = lines.pop()
        for line in lines:
            self._on_command(line.strip(b"\r"), now_ns)

    def close(self) -> bytes:
        """The transport is letting go of the port: what to write first (QT, laser off)."""
        self._procedure = None
        self.state = "idle"
        return GOODBYE

    # --- what the transport and the replay read -----------------------------------------------

    @property
    def running(self) -> bool:
        """Active and not given up."""
        return self._procedure is not None

    def deadline_ns(self) -> int | None:
        """None: the session keeps no timer of its own; feed it at the transport's read
        timeout (tens of ms) so that its answer and stall timeouts run."""
        return None

    @property
    def stall_timeout_ns(self) -> int:
        """No scan for this long while streaming is a stall (default max(0.25 s, 5 periods))."""
        g = self.geometry
        default = max(0.25, 5 * g.scan_period_s) if g is not None else 0.25
        return int(1e9 * (self._stall_timeout_s or default))

    def silent(self, now_ns: int) -> bool:
        """No scan read for `SILENT_AFTER_PERIODS` scan periods by `now_ns` (or none yet). A
        stall recovery waits longer (`stall_timeout_ns`), but a robot must not drive blind
        meanwhile: a silent sensor counts as down."""
        last, g = self.last_scan_received_ns, self.geometry
        if last is None or g is None:
            return True
        return now_ns - last > SILENT_AFTER_PERIODS * g.scan_period_s * 1e9

    def errors(self) -> dict[str, int]:
        """Parser counts, garbage bytes and the session's own counts."""
        errors = {kind: self.parser.errors[kind] for kind in ERROR_KINDS}
        errors["garbage_bytes"] = self.parser.garbage_bytes
        errors.update(self.counts)
        return errors

    # --- reading the exchange (both ways) ---------------------------------------------------

    def _on_command(self, line: bytes, now_ns: int) -> None:
        self.parser.reset()
        body = line.split(b";", 1)[0]
        if body == b"QT":
            self.stream = None
        elif body == b"TM0":
            self._trips, self._unwrapper, self._tm1_sent = [], Unwrapper24(), None
        elif body == b"TM1":
            self._tm1_sent = now_ns
        elif body == b"TM2":
            if self._trips and self.geometry is not None:
                window = max(5, round(1.0 / self.geometry.scan_period_s))
                offset = offset_from_round_trips(self._trips)
                self._clock = ScanClock(offset, self._unwrapper, window)
            self._trips = None
        elif body[:2] in (b"MD", b"MS"):
            try:
                self.stream = ScanRequest.from_echo(body)
            except ScipError:
                self.stream = None

    def _on_reply(self, reply: Reply, received_ns: int) -> str:
        if reply.command == "PP" and reply.status == "00" and reply.parameters:
            try:
                self.geometry = ScanGeometry.from_pp(reply.parameters)
                self.parameters, self._geometry_error = dict(reply.parameters), ""
            except ScipError as e:
                self.geometry, self._geometry_error = None, str(e)
        elif reply.command == "TM1" and reply.status == "00" and reply.timestamp is not None:
            if self._trips is not None and self._tm1_sent is not None:
                sensor_ms = self._unwrapper.unwrap(reply.timestamp)
                self._trips.append(RoundTrip(self._tm1_sent, received_ns, sensor_ms))
                self._tm1_sent = None
        elif (
            self.stream is not None
            and reply.command == self.stream.code
            and reply.status == "99"
            and reply.scan is not None
            and reply.timestamp is not None
        ):
            return self._on_scan(reply, self.stream, received_ns)
        return OTHER

    def _on_scan(self, reply: Reply, request: ScanRequest, received_ns: int) -> str:
        echo = reply.scan
        assert echo is not None and reply.timestamp is not None
        if not answers(request, echo):
            self.counts["mismatched_replies"] += 1
            return MISMATCH
        g, clock = self.geometry, self._clock
        if g is None or clock is None:
            return UNUSABLE
        key = (echo.start, echo.n_values, echo.cluster)
        angles = self._angles.get(key)
        if angles is None:
            angles = self._angles[key] = g.angles(*key)
        scan = Scan(
            ranges=g.ranges_m(reply.values()),
            angles=angles,
            stamp_ns=clock.stamp(reply.timestamp, received_ns),
            range_min=g.range_min_m,
            range_max=g.range_max_m,
        )
        if self.state == "connecting" and self._procedure is not None:
            self.state, self.detail = "streaming", ""
            self._out.events.append(ScipEvent("streaming"))
        self._out.scans.append(scan)
        self.last_scan_received_ns = received_ns
        return SCAN

    # --- the active procedure (a generator: each `yield` waits for the next input) -------------

    def _resume(self, read: _Read) -> None:
        assert self._procedure is not None
        try:
            self._procedure.send(read)
        except StopIteration:
            self._procedure = None

    def _write(self, command: bytes) -> None:
        self._on_command(command, self._now)
        self._out.writes.append(command + LF)

    def _fault(self, detail: str) -> None:
        self.state, self.detail = "connecting", detail
        self._out.events.append(ScipEvent("fault", detail))

    def _run(self) -> Generator[None, _Read, None]:
        """Set up and stream until `max_failures` failures in a row."""
        failures = 0
        while True:
            try:
                yield from self._set_up()
                yield from self._stream()
            except _Fault as fault:
                failures = 1 if fault.scans else failures + 1
                self._fault(str(fault))
                if failures >= self._max_failures:
                    break
                self.counts["recoveries"] += 1
                try:
                    yield from self._stop_and_drain()
                except _Fault as endless:
                    self._fault(str(endless))
                    break
        self.state = "gave_up"
        self._out.events.append(ScipEvent("gave_up", self.detail))

    def _read(self) -> Generator[None, _Read, _Read]:
        if self._backlog:
            replies, self._backlog = self._backlog, []
            return _Read(replies, self._backlog_ns, 0, 0)
        return (yield)

    def _transact(
        self, command: bytes
    ) -> Generator[None, _Read, tuple[Reply | None, int, list[Reply]]]:
        """Send a command; return its reply (matched by echo), the reply's receipt time and
        the other replies that came first. The reply is None after the answer timeout."""
        self._write(command)
        now = self._now
        deadline = now + self._answer_timeout_ns
        others: list[Reply] = []
        while now < deadline:
            read = yield from self._read()
            now = read.now_ns
            for i, (reply, _) in enumerate(read.replies):
                if reply.echo == command:
                    others.extend(r for r, _ in read.replies[:i])
                    self._backlog, self._backlog_ns = read.replies[i + 1 :], now
                    return reply, now, others
            others.extend(r for r, _ in read.replies)
        self.counts["timeouts"] += 1
        return None, now, others

    def _expect(self, command: bytes, ok: tuple[str, ...]) -> Generator[None, _Read, Reply]:
        reply, _, _ = yield from self._transact(command)
        name = command.decode("ascii")
        if reply is None:
            raise _Fault(f"no answer to {name}")
        if reply.status not in ok:
            self.counts["device_errors"] += 1
            meaning = status_meaning(reply.command, reply.status)
            raise _Fault(f"{name} answered {reply.status}: {meaning}")
        return reply

    def _set_up(self) -> Generator[None, _Read, None]:
        yield from self._handshake()
        yield from self._identify()
        yield from self._sync_time()
        g = self.geometry
        assert g is not None
        request = ScanRequest("MD", g.amin, g.amax, self._cluster, 0, 0)
        yield from self._expect(request.command(), ("00",))

    def _handshake(self) -> Generator[None, _Read, None]:
        """QT until the sensor answers `00` in SCIP 2.0, curing the known bad start states."""
        for _ in range(MAX_HANDSHAKE_TRIES):
            rx_before = self.rx_bytes
            qt, _, others = yield from self._transact(b"QT")
            if others or (qt is None and self.rx_bytes > rx_before):
                yield from self._stop_and_drain()  # a stream was running, or junk: start clean
                continue
            if qt is None:
                continue
            if qt.status == "00":
                return
            if qt.status == "0E":  # stuck in time-adjust mode
                yield from self._transact(b"TM2")
            elif len(qt.status) == 1:  # SCIP 1.1 (URG-04LX power-up)
                yield from self._transact(b"SCIP2.0")
            else:
                self.counts["device_errors"] += 1
        raise _Fault("no SCIP 2.0 answer to QT")

    def _identify(self) -> Generator[None, _Read, None]:
        version = (yield from self._expect(b"VV", ("00",))).parameters or {}
        parameters = (yield from self._expect(b"PP", ("00",))).parameters or {}
        state = (yield from self._expect(b"II", ("00",))).parameters or {}
        if not parameters or self.geometry is None:
            raise _Fault(self._geometry_error or "PP reply without parameters")
        self.info = SensorInfo(version, parameters, state, self.geometry)

    def _sync_time(self) -> Generator[None, _Read, None]:
        yield from self._expect(b"TM0", ("00", "02"))
        answered = 0
        for _ in range(self._sync_round_trips):
            reply, _, _ = yield from self._transact(b"TM1")
            if reply is not None and reply.status == "00" and reply.timestamp is not None:
                answered += 1
        yield from self._expect(b"TM2", ("00", "03"))
        if answered < max(1, self._sync_round_trips // 2):
            raise _Fault(f"time sync: {answered} of {self._sync_round_trips} TM1 answers")

    def _stream(self) -> Generator[None, _Read, None]:
        request = self.stream
        assert request is not None
        stall_ns = self.stall_timeout_ns
        last_scan = self._now
        scans = 0
        while True:
            read = yield from self._read()
            received = read.now_ns
            for reply, verdict in read.replies:
                if verdict == SCAN:
                    last_scan, scans = received, scans + 1
                elif verdict == MISMATCH:
                    echo = reply.echo.decode("ascii", "replace")
                    asked = request.command().decode("ascii")
                    raise _Fault(f"scan reply {echo} does not match the request {asked}", scans)
                elif reply.command == request.code and reply.status in ("00", "98"):
                    continue  # the ack, or "resumed after an error"
                elif reply.command == request.code:
                    self.counts["device_errors"] += 1
                    meaning = status_meaning(reply.command, reply.status)
                    raise _Fault(f"MD status {reply.status}: {meaning}", scans)
                else:
                    self.counts["unexpected_replies"] += 1
            if read.parse_errors:
                raise _Fault("checksum or layout error in the scan stream", scans)
            if received - last_scan > stall_ns:
                self.counts["stalls"] += 1
                raise _Fault(f"no scan for {(received - last_scan) / 1e9:.2f} s", scans)

    def _stop_and_drain(self) -> Generator[None, _Read, None]:
        """QT, then discard what comes (unparsed) until the line has been quiet for a while;
        QT again every half second while data keeps coming."""
        g = self.geometry
        quiet_ns = int(1e9 * (max(0.1, 2.5 * g.scan_period_s) if g is not None else 0.25))
        self._write(b"QT")
        self._draining, self._backlog = True, []
        start = last = last_qt = self._now
        try:
            while True:
                read = yield
                now = read.now_ns
                if read.n_bytes:
                    last = now
                elif now - last >= quiet_ns:
                    break
                if now - start > DRAIN_LIMIT_NS:
                    raise _Fault("the sensor does not stop sending")
                if now - last_qt > DRAIN_QT_INTERVAL_NS:
                    self._write(b"QT")
                    last_qt = now
        finally:
            self._draining = False
        self.parser.reset()
