"""Recorded device bytes → the readings the drivers published, through the drivers' own sessions.

Each class is fed the bytes of one device in recorded order (`feed(direction, stamp_ns, data)`)
and hands both directions to the protocol session the driver runs (`KobukiSession`,
`ScipSession`), passively: what the host wrote (tx) tells when the driver (re)connected,
synchronised time or started streaming; what it read (rx) goes through the same parser,
odometry, geometry and time sync. Stamps stay on the recording's clock; the replay robot maps
them to its caller's.
"""

from __future__ import annotations

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.session import SESSION_ERROR_KINDS, ScipSession
from sli.drivers.kobuki.session import KobukiConfig, KobukiSession


class KobukiReplay:
    """Kobuki bytes → odometry and safety inputs, as `KobukiDriver` derives them: a passive
    `KobukiSession` told both directions (a request extra written while no handshake runs
    marks a reconnection, and the session decides, as the driver's does, whether the odometry
    resumes or starts afresh)."""

    def __init__(self, name: str = "kobuki", config: KobukiConfig | None = None) -> None:
        self.name = name
        self._session = KobukiSession(config)

    @property
    def odometry(self) -> Odometry | None:
        return self._session.odometry

    @property
    def safety(self) -> SafetyInputs:
        return self._session.safety

    def feed(self, direction: str, stamp_ns: int, data: bytes) -> None:
        if direction == "tx":
            self._session.sent(data, stamp_ns)
        else:
            self._session.feed(data, stamp_ns)

    def status(self, now_ns: int) -> DeviceStatus:
        s = self._session
        last = s.last_frame_ns
        fresh = last is not None and now_ns - last <= s.feedback_timeout_ns
        return DeviceStatus(self.name, s.connected and fresh, f"replay: {self._detail()}")

    def _detail(self) -> str:
        s = self._session
        if s.handshake is not None:
            refused = s.handshake.refused
            return f"firmware {s.handshake.firmware} refused" if refused else "handshake"
        return str(s.info) if s.info is not None else "no data yet"

    def errors(self) -> dict[str, int]:
        return self._session.parser.counters.as_dict()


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
        """Connected as the live driver reports it: streaming and not silent."""
        session = self._session
        g = session.geometry
        model = g.model if g and g.model else "laser"
        streaming = session.stream is not None and not session.silent(now_ns)
        return DeviceStatus(self.name, streaming, f"replay: {model}")

    def errors(self) -> dict[str, int]:
        """The reply parser's counts and the replies that did not answer their request."""
        errors = self._session.errors()
        return {
            **{k: v for k, v in errors.items() if k not in SESSION_ERROR_KINDS},
            "mismatched_replies": errors["mismatched_replies"],
        }
