"""Recorded device bytes → the readings the drivers published, through the drivers' own codecs.

Each class is fed the bytes of one device in recorded order (`feed(direction, stamp_ns, data)`)
and follows the driver's state from both directions: what the host wrote (tx) tells when the
driver (re)connected, synchronised time or started streaming; what it read (rx) goes through
the same parser, odometry, geometry and time-sync code the driver runs. Stamps stay on the
recording's clock; the replay robot maps them to its caller's.
"""

from __future__ import annotations

from dataclasses import dataclass

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.session import SESSION_ERROR_KINDS, ScipSession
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
    """SCIP 2.0 bytes → scans, as `HokuyoDevice` publishes them: a passive `ScipSession` told
    both directions. Geometry comes from the recorded PP reply (and with it the model's
    error-code table), the host clock from the recorded TM0/TM1/TM2 exchange (the TM1 round
    trips use the stamps of the recorded command and reply, so replayed scan stamps match the
    live ones to within the few µs between a write and its tap).
    """

    def __init__(self, name: str = "hokuyo") -> None:
        self.name = name
        self._session = ScipSession()
        self.scan: Scan | None = None
        self.scans = 0

    @property
    def geometry(self) -> ScanGeometry | None:
        return self._session.geometry

    @property
    def parameters(self) -> dict[str, str]:
        return self._session.parameters

    def feed(self, direction: str, stamp_ns: int, data: bytes) -> None:
        if direction == "tx":
            self._session.sent(data, stamp_ns)
            return
        scans = self._session.feed(data, stamp_ns).scans
        if scans:
            self.scan = scans[-1]
            self.scans += len(scans)

    def status(self, now_ns: int) -> DeviceStatus:
        session = self._session
        fresh = self.scan is not None and now_ns - self.scan.stamp_ns <= session.stall_timeout_ns
        g = session.geometry
        model = g.model if g and g.model else "laser"
        return DeviceStatus(self.name, session.stream is not None and fresh, f"replay: {model}")

    def errors(self) -> dict[str, int]:
        """The reply parser's counts and the replies that did not answer their request."""
        errors = self._session.errors()
        return {
            **{k: v for k, v in errors.items() if k not in SESSION_ERROR_KINDS},
            "mismatched_replies": errors["mismatched_replies"],
        }
