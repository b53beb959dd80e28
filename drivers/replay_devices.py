"""Recorded device bytes → the readings the drivers published, through the drivers' own codecs.

Each class is fed the bytes of one device in recorded order (`feed(direction, stamp_ns, data)`)
and follows the driver's state from both directions: what the host wrote (tx) tells when the
driver (re)connected, synchronised time or started streaming; what it read (rx) goes through
the same parser, odometry, geometry and time-sync code the driver runs. Stamps stay on the
recording's clock; the replay robot maps them to its caller's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import Reply, ReplyParser
from sli.drivers.hokuyo.scip import ScipError
from sli.drivers.hokuyo.timesync import (
    RoundTrip,
    ScanClock,
    Unwrapper24,
    offset_from_round_trips,
)
from sli.drivers.kobuki.codec import (
    Feedback,
    FirmwareVersion,
    HardwareVersion,
    RequestExtra,
    UniqueId,
)
from sli.drivers.kobuki.driver import SUPPORTED_FIRMWARE_MAJOR, KobukiConfig
from sli.drivers.kobuki.odometry import KobukiOdometry
from sli.drivers.kobuki.parser import command_parser, feedback_parser
from sli.drivers.kobuki.readings import feedback_readings


@dataclass
class _Handshake:
    hardware: HardwareVersion | None = None
    firmware: FirmwareVersion | None = None
    unique_id: UniqueId | None = None
    refused: bool = False


class KobukiReplay:
    """Kobuki bytes → odometry and safety inputs, as `KobukiDriver` derives them.

    A request-extra written while the link was up marks a (re)connection: the driver reopened
    the port, so the bytes of the earlier connection are not continued, and frames count only
    once the base has told its versions and id (then the odometry resumes for the same base and
    starts afresh for another, as in the driver). Frames before any request (a tap attached to
    a running driver) count at once.
    """

    def __init__(self, name: str = "kobuki", config: KobukiConfig | None = None) -> None:
        self.name = name
        self._timeout_ns = int((config or KobukiConfig()).feedback_timeout_s * 1e9)
        self._rx = feedback_parser()
        self._tx = command_parser()
        self._odometry = KobukiOdometry()
        self._handshake: _Handshake | None = None
        self._unique_id: UniqueId | None = None
        self._detail = "no data yet"
        self.connected = False
        self.feedback: Feedback | None = None
        self.odometry: Odometry | None = None
        self.safety = SafetyInputs()
        self.frames = 0
        self.last_frame_ns: int | None = None

    def feed(self, direction: str, stamp_ns: int, data: bytes) -> None:
        if direction == "tx":
            for frame in self._tx.feed(data, stamp_ns):
                requests = any(isinstance(c, RequestExtra) for c in frame.commands)
                if requests and self._handshake is None:
                    self._rx.finish()
                    self._handshake = _Handshake()
                    self.connected = False
                    self._detail = "handshake"
            return
        for fb in self._rx.feed(data, stamp_ns):
            self._on_feedback(fb)

    def _on_feedback(self, fb: Feedback) -> None:
        hs = self._handshake
        if hs is not None:
            if hs.refused:
                return
            hs.hardware = fb.hardware_version or hs.hardware
            hs.firmware = fb.firmware_version or hs.firmware
            hs.unique_id = fb.unique_id or hs.unique_id
            if hs.firmware is not None and hs.firmware.major != SUPPORTED_FIRMWARE_MAJOR:
                hs.refused = True
                self._detail = f"firmware {hs.firmware} refused"
                return
            if not (hs.hardware and hs.firmware and hs.unique_id):
                return
            if self._unique_id is not None and self._unique_id == hs.unique_id:
                self._odometry.resume()
            else:
                self._odometry.rebaseline()
            self._unique_id = hs.unique_id
            self._handshake = None
            self._detail = f"hardware {hs.hardware}, firmware {hs.firmware}, id {hs.unique_id}"
        self.connected = True
        self.feedback = fb
        self.frames += 1
        self.last_frame_ns = fb.stamp_ns
        readings = feedback_readings(self._odometry, fb)
        if readings is not None:
            self.odometry, self.safety = readings

    def status(self, now_ns: int) -> DeviceStatus:
        fresh = self.last_frame_ns is not None and now_ns - self.last_frame_ns <= self._timeout_ns
        return DeviceStatus(self.name, self.connected and fresh, f"replay: {self._detail}")

    def errors(self) -> dict[str, int]:
        return self._rx.counters.as_dict()


class HokuyoReplay:
    """SCIP 2.0 bytes → scans, as `HokuyoDevice` publishes them.

    Geometry comes from the recorded PP reply, and with it the model's error-code table (a
    UTM-30LX's "no object" is +inf, other codes NaN); the host clock from the recorded TM0/TM1/TM2
    exchange (the TM1 round trips use the stamps of the recorded command and reply, so replayed
    scan stamps match the live ones to within the few µs between a write and its tap). Scans
    count only while a scan stream is running: from an MD/MS command to the next QT (the driver
    sends QT to stop, and drains what follows unparsed). Every command resets the parser, as
    the driver's is idle or reset whenever it sends one.
    """

    def __init__(self, name: str = "hokuyo") -> None:
        self.name = name
        self._parser = ReplyParser()
        self._tx_partial = b""
        self._stream_code: str | None = None
        self._trips: list[RoundTrip] | None = None
        self._unwrapper = Unwrapper24()
        self._tm1_sent: int | None = None
        self._clock: ScanClock | None = None
        self._angles: dict[tuple[int, int, int], np.ndarray] = {}
        self.geometry: ScanGeometry | None = None
        self.parameters: dict[str, str] = {}
        self.scan: Scan | None = None
        self.scans = 0
        self.refused = 0  # scan replies that came with no geometry or clock to decode them

    def feed(self, direction: str, stamp_ns: int, data: bytes) -> None:
        if direction == "tx":
            lines = (self._tx_partial + data).split(b"\n")
            self._tx_partial = lines.pop()
            for line in lines:
                self._on_command(line.strip(b"\r"), stamp_ns)
            return
        for reply in self._parser.feed(data):
            self._on_reply(reply, stamp_ns)

    def _on_command(self, command: bytes, stamp_ns: int) -> None:
        self._parser.reset()
        body = command.split(b";", 1)[0]
        if body == b"QT":
            self._stream_code = None
        elif body == b"TM0":
            self._trips, self._unwrapper, self._tm1_sent = [], Unwrapper24(), None
        elif body == b"TM1":
            self._tm1_sent = stamp_ns
        elif body == b"TM2":
            if self._trips and self.geometry is not None:
                window = max(5, round(1.0 / self.geometry.scan_period_s))
                offset = offset_from_round_trips(self._trips)
                self._clock = ScanClock(offset, self._unwrapper, window)
            self._trips = None
        elif body[:2] in (b"MD", b"MS"):
            self._stream_code = body[:2].decode("ascii")

    def _on_reply(self, reply: Reply, received_ns: int) -> None:
        if reply.command == "PP" and reply.status == "00" and reply.parameters:
            try:
                self.geometry = ScanGeometry.from_pp(reply.parameters)
                self.parameters = dict(reply.parameters)
            except ScipError:
                self.geometry = None
        elif reply.command == "TM1" and reply.status == "00" and reply.timestamp is not None:
            if self._trips is not None and self._tm1_sent is not None:
                sensor_ms = self._unwrapper.unwrap(reply.timestamp)
                self._trips.append(RoundTrip(self._tm1_sent, received_ns, sensor_ms))
                self._tm1_sent = None
        elif (
            reply.command == self._stream_code
            and reply.status == "99"
            and reply.scan is not None
            and reply.timestamp is not None
        ):
            self._publish(reply, received_ns)

    def _publish(self, reply: Reply, received_ns: int) -> None:
        g, clock, request = self.geometry, self._clock, reply.scan
        assert request is not None and reply.timestamp is not None
        if g is None or clock is None:
            self.refused += 1
            return
        key = (request.start, request.n_values, request.cluster)
        angles = self._angles.get(key)
        if angles is None:
            angles = self._angles[key] = g.angles(*key)
        self.scan = Scan(
            ranges=g.ranges_m(reply.values()),
            angles=angles,
            stamp_ns=clock.stamp(reply.timestamp, received_ns),
            range_min=g.range_min_m,
            range_max=g.range_max_m,
        )
        self.scans += 1

    def status(self, now_ns: int) -> DeviceStatus:
        g = self.geometry
        period_ns = int(1e9 * max(0.25, 5 * g.scan_period_s)) if g else 250_000_000
        fresh = self.scan is not None and now_ns - self.scan.stamp_ns <= period_ns
        model = g.model if g and g.model else "laser"
        return DeviceStatus(self.name, self._stream_code is not None and fresh, f"replay: {model}")

    def errors(self) -> dict[str, int]:
        return {**self._parser.errors, "garbage_bytes": self._parser.garbage_bytes}
