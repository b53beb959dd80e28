"""The Kobuki protocol as a state machine over bytes and host time (sans-IO).

`KobukiSession` owns no port, thread or clock: a transport hands it what it read and when
(`feed(data, now_ns)`), and gets back the feedback frames, events and bytes to write
(`KobukiOutput`); `deadline_ns()` says when it next needs to hear the time.

- Active (`open(now_ns)` on a freshly opened port; the pyserial driver, in-process tests):
  request extra (hardware/firmware version, unique id), re-sent every `extra_retry_s` until all
  three answers came, within `handshake_timeout_s`; firmware major must be 1. Then every frame
  is folded into odometry and safety inputs, and the base-control command is (re)sent every
  `send_period_s`, at once when it changes, and forced to zero when the user has not commanded
  for `command_timeout_s` (the base has no watchdog). No feedback for `feedback_timeout_s`
  loses the link, with a stop written first: the base would otherwise keep its last command.
- Passive (never opened; the replay of a recording): `sent(data, stamp)` for what the host
  wrote and `feed(data, stamp)` for what it read. A request extra written while no handshake
  runs marks a (re)connection; frames before any request (a tap attached to a running driver)
  count at once.

Both ways share the handshake's reading of the answers and the reconnection rule: the same base
(unique id, clock running on) resumes its odometry with the motion made meanwhile, another one
(or a firmware this driver does not speak) does not.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

from sli.drivers.base import Odometry, SafetyInputs
from sli.drivers.kobuki.clock import FrameClock
from sli.drivers.kobuki.codec import (
    BaseControl,
    Extra,
    Feedback,
    FirmwareVersion,
    HardwareVersion,
    RequestExtra,
    Sequence,
    SubPayload,
    UniqueId,
    encode_records,
)
from sli.drivers.kobuki.odometry import KobukiOdometry
from sli.drivers.kobuki.parser import FrameParser, command_parser, feedback_parser
from sli.drivers.kobuki.readings import feedback_readings

SUPPORTED_FIRMWARE_MAJOR = 1
STOP = BaseControl(0, 0)
ALL_EXTRAS = int(Extra.HARDWARE_VERSION | Extra.FIRMWARE_VERSION | Extra.UNIQUE_ID)


def _ns(seconds: float) -> int:
    return int(seconds * 1e9)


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
class KobukiEvent:
    """`kind`: "connected" (`detail` describes the base), "lost" (no answer, no feedback),
    "refused" (a firmware this driver does not speak); the last two end an active session."""

    kind: str
    detail: str


@dataclass
class KobukiOutput:
    writes: list[bytes] = field(default_factory=list)  # to the base, in order
    feedback: list[Feedback] = field(default_factory=list)  # frames that counted
    events: list[KobukiEvent] = field(default_factory=list)


@dataclass
class Handshake:
    started_ns: int
    last_request_ns: int | None = None
    frames: int = 0
    hardware: HardwareVersion | None = None
    firmware: FirmwareVersion | None = None
    unique_id: UniqueId | None = None
    refused: bool = False


class KobukiSession:
    def __init__(self, config: KobukiConfig | None = None, port: str = "the Kobuki port") -> None:
        self.config = cfg = config or KobukiConfig()
        self.port = port  # for messages only
        self._send_period_ns = _ns(cfg.send_period_s)
        self._command_timeout_ns = _ns(cfg.command_timeout_s)
        self.feedback_timeout_ns = _ns(cfg.feedback_timeout_s)
        self._handshake_timeout_ns = _ns(cfg.handshake_timeout_s)
        self._extra_retry_ns = _ns(cfg.extra_retry_s)
        self.parser: FrameParser[Feedback] = feedback_parser()
        self._tx = command_parser()
        self._odometry = KobukiOdometry()
        self._clock = FrameClock()
        self.handshake: Handshake | None = None
        self.active = False
        self.connected = False
        self.connects = 0
        self.info: DeviceInfo | None = None
        self.feedback: Feedback | None = None
        self.odometry: Odometry | None = None
        self.safety = SafetyInputs()
        self.frames = 0
        self.last_frame_ns: int | None = None
        self._recent: deque[int] = deque()  # stamps of the last second's frames
        self._last_frame_host_ns = 0  # newest frame on this connection (or its start)
        # the user's side
        self._command: tuple[BaseControl, int] = (STOP, 0)
        self.outbox: deque[SubPayload] = deque()
        self._sent: BaseControl | None = None
        self._next_send_ns = 0
        self.command_timed_out = False
        self._out = KobukiOutput()

    # --- inputs -----------------------------------------------------------------------------

    def open(self, now_ns: int) -> KobukiOutput:
        """A port was (re)opened: its bytes start afresh; start the handshake."""
        self._out = KobukiOutput()
        self.active = True
        self._start_handshake(now_ns)
        self._last_frame_host_ns = now_ns
        self._timers(now_ns)
        return self._out

    def feed(self, data: bytes, now_ns: int) -> KobukiOutput:
        """Bytes read from the base at host time `now_ns` (b"" when only time passed)."""
        self._out = KobukiOutput()
        frames = self.parser.feed(data, now_ns) if data else []
        if frames:
            self._last_frame_host_ns = now_ns
        was_active = self.active
        for fb in frames:
            if was_active and not self.active:
                break  # the handshake refused the base: its frames no longer count
            self._on_feedback(fb)
        if self.active:
            self._timers(now_ns)
        return self._out

    def sent(self, data: bytes, now_ns: int) -> None:
        """Passive: bytes the host wrote to the base at `now_ns`."""
        for frame in self._tx.feed(data, now_ns):
            requests = any(isinstance(c, RequestExtra) for c in frame.commands)
            if requests and self.handshake is None:
                self._start_handshake(now_ns)

    def set_command(self, command: BaseControl, now_ns: int) -> bool:
        """The user's base control from `now_ns` on; True when it should go out at once."""
        previous = self._command[0]
        self._command = (command, now_ns)
        return command != previous or self.command_timed_out

    def close(self) -> bytes:
        """The transport is letting go of the port: what to write first (a stop, if the base
        may be moving on a command of ours)."""
        stop = encode_records(STOP) if self.active and self.connected else b""
        self._end()
        return stop

    def deadline_ns(self) -> int | None:
        """When the session next needs `feed` to be called even if nothing arrives (None when
        it is not running the link: nothing to time)."""
        if not self.active:
            return None
        hs = self.handshake
        if hs is not None:
            retry_at = (hs.last_request_ns or hs.started_ns) + self._extra_retry_ns
            return min(hs.started_ns + self._handshake_timeout_ns, retry_at)
        deadline = min(self._last_frame_host_ns + self.feedback_timeout_ns, self._next_send_ns)
        command, at = self._command
        if command != STOP and not self.command_timed_out:
            deadline = min(deadline, at + self._command_timeout_ns)
        return deadline

    def frame_rate(self) -> float:
        """Frames per second over the last second (0 with fewer than two)."""
        recent = self._recent
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max((recent[-1] - recent[0]) * 1e-9, 1e-6)

    # --- both ways ---------------------------------------------------------------------------

    def _start_handshake(self, now_ns: int) -> None:
        self.parser.finish()  # bytes of an earlier connection are not continued
        self._clock.reset()
        self.handshake = Handshake(started_ns=now_ns)
        self.connected = False

    def _on_feedback(self, fb: Feedback) -> None:
        if fb.basic_sensor is not None:  # stamped when the base sent it, not when it was read
            fb = replace(fb, stamp_ns=self._clock.stamp(fb.basic_sensor.timestamp_ms, fb.stamp_ns))
        hs = self.handshake
        if hs is not None:
            if hs.refused:
                return
            hs.frames += 1
            hs.hardware = fb.hardware_version or hs.hardware
            hs.firmware = fb.firmware_version or hs.firmware
            hs.unique_id = fb.unique_id or hs.unique_id
            if hs.firmware is not None and hs.firmware.major != SUPPORTED_FIRMWARE_MAJOR:
                hs.refused = True
                self._lose(
                    "refused",
                    f"Kobuki on {self.port} runs firmware {hs.firmware}; this driver"
                    f" speaks major version {SUPPORTED_FIRMWARE_MAJOR} only",
                )
                return
            if not (hs.hardware and hs.firmware and hs.unique_id):
                return
            self._on_connected(DeviceInfo(hs.hardware, hs.firmware, hs.unique_id))
        self.connected = True
        self.feedback = fb
        self.frames += 1
        self.last_frame_ns = fb.stamp_ns
        self._recent.append(fb.stamp_ns)
        while fb.stamp_ns - self._recent[0] > 1_000_000_000:
            self._recent.popleft()
        readings = feedback_readings(self._odometry, fb)
        if readings is not None:
            self.odometry, self.safety = readings
        self._out.feedback.append(fb)

    def _on_connected(self, info: DeviceInfo) -> None:
        self.handshake = None
        self._command = (STOP, 0)  # a command from before the loss is not resumed
        self.outbox.clear()
        self._sent = None
        self._next_send_ns = 0
        if self.info is not None and self.info.unique_id == info.unique_id:
            self._odometry.resume()  # the same base: its counters ran on meanwhile
        else:
            self._odometry.rebaseline()
        self.info = info
        self.connects += 1
        self._recent.clear()
        self._out.events.append(KobukiEvent("connected", str(info)))

    # --- active only ---------------------------------------------------------------------------

    def _write(self, *records: SubPayload) -> None:
        self._out.writes.append(encode_records(*records))

    def _end(self) -> None:
        self.active = False
        self.connected = False
        self.handshake = None
        self.outbox.clear()

    def _lose(self, kind: str, detail: str) -> None:
        self._out.events.append(KobukiEvent(kind, detail))
        if self.active:
            self._end()

    def _timers(self, now_ns: int) -> None:
        if not self.active:
            return
        hs = self.handshake
        if hs is not None:
            if now_ns - hs.started_ns >= self._handshake_timeout_ns:
                got = "no feedback" if hs.frames == 0 else "no version answer"
                self._lose(
                    "lost",
                    f"Kobuki on {self.port}: {got} within {self.config.handshake_timeout_s:.1f}"
                    " s (is the base switched on?)",
                )
            elif hs.last_request_ns is None or now_ns - hs.last_request_ns >= self._extra_retry_ns:
                self._write(RequestExtra(ALL_EXTRAS))
                hs.last_request_ns = now_ns
            return
        silent_ns = now_ns - self._last_frame_host_ns
        if silent_ns > self.feedback_timeout_ns:
            self._write(STOP)  # the base keeps its last command: stop it while it may hear
            self._lose("lost", f"no feedback from {self.port} for {silent_ns / 1e9:.2f} s")
            return
        self._send_command(now_ns)

    def _send_command(self, now_ns: int) -> None:
        command, at = self._command
        timed_out = now_ns - at > self._command_timeout_ns
        if timed_out:
            command = STOP
        # Set before the write: whoever sees the stop on the wire also sees why.
        self.command_timed_out = timed_out
        if command != self._sent or self.outbox or now_ns >= self._next_send_ns:
            extras = []
            while self.outbox:
                extras.append(self.outbox.popleft())
            self._write(command, *extras)
            self._sent = command
            self._next_send_ns = now_ns + self._send_period_ns
