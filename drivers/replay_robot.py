"""The replay robot (`--robot replay --replay FILE.mcap`): a recording behind the Robot interface.

Contract:
- `ReplayRobot(path)` opens the recording (RobotError, one line, if it is not one); `start()`
  reads its first message (RobotError if it holds none).
- `poll(now_ns)`: the first call pins the recording's first message to `now_ns`; each call then
  hands over every message recorded up to `first + (now_ns − first poll)`. Whatever clock the
  loop runs gives the pace: the real clock replays at recorded timing, the loop's virtual clock
  (`--fast`) as fast as the loop ticks, the recording advancing by the virtual time elapsed.
- Raw device bytes go through the drivers' codecs (`replay_devices`): Kobuki frames → the
  driver's odometry and safety inputs; SCIP replies → scans with the geometry of the recorded PP
  reply and the clock of the recorded time sync. A device without raw bytes in the recording
  (an imported log, a simulator run) is replayed from its decoded messages (`/scan`, `/odom`,
  `/safety`): JSON in format 1, where a scan's `no_return` nulls come back as +inf and its other
  nulls as NaN; ROS 2 CDR in format 2 (`recording_ros2`), where +inf and NaN are kept as such.
- Readings are stamped on the caller's clock (recorded stamp mapped like the log time), so the
  loop's staleness checks see the recorded ages.
- `set_velocity` and `beep` are kept in `commands` / `beeps` (for tests and reports), never
  acted on. `tracks()` is None: a recording has no tracker of its own.
- `finished()` is True once every message has been handed over (a file cut short ends at the
  cut; `truncated` then says so).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections import deque
from pathlib import Path
from typing import Any

from sli.drivers import recording_ros2
from sli.drivers.base import DeviceStatus, Odometry, Robot, RobotError, SafetyInputs, Scan, Tracks
from sli.drivers.recording_format import (
    RAW_ENCODING,
    TOPIC_ODOM,
    TOPIC_SAFETY,
    TOPIC_SCAN,
    RecordingError,
    odometry_from_json,
    safety_from_json,
    scan_from_json,
)
from sli.drivers.recording_reader import RecordedMessage, RecordingReader
from sli.drivers.replay_devices import HokuyoReplay, KobukiReplay

MAX_KEPT_COMMANDS = 100_000

_DECODERS = {
    TOPIC_SCAN: scan_from_json,
    TOPIC_ODOM: odometry_from_json,
    TOPIC_SAFETY: safety_from_json,
}


# format 2 (recording_ros2): (topic, ROS 2 type) -> reading
_CDR_DECODERS = {
    (TOPIC_SCAN, "sensor_msgs/msg/LaserScan"): recording_ros2.scan_from_message,
    (TOPIC_ODOM, "nav_msgs/msg/Odometry"): recording_ros2.odometry_from_message,
}


class ReplayRobot(Robot):
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._reader = RecordingReader(self.path)
        except RecordingError as e:
            raise RobotError(str(e)) from None
        self._messages = self._reader.messages()
        self._next: RecordedMessage | None = None
        self._exhausted = False
        self._kobuki: KobukiReplay | None = None
        self._hokuyo: HokuyoReplay | None = None
        self._decoded: dict[str, Any] = {}  # topic -> latest decoded reading
        self._origin_rec: int | None = None
        self._origin_poll: int | None = None
        self._position_ns = 0  # recording time handed over so far
        self._mapped: dict[str, tuple[Any, Any]] = {}  # kind -> (source reading, mapped copy)
        self.unreadable = 0  # decoded messages that did not parse
        self.ignored_protocols: set[str] = set()
        self.commands: deque[tuple[int, float, float]] = deque(maxlen=MAX_KEPT_COMMANDS)
        self.beeps: deque[int] = deque(maxlen=MAX_KEPT_COMMANDS)
        self._last_poll = 0
        self._closed = False

    # ----- lifecycle -----

    def start(self) -> None:
        if self._origin_rec is not None:
            return
        self._next = self._read_next()
        if self._next is None:
            raise RobotError(f"{self.path} holds no messages to replay")
        self._origin_rec = self._next.log_time_ns

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._messages.close()
            self._reader.close()

    @property
    def start_ns(self) -> int:
        """Log time of the recording's first message (on the recording's clock)."""
        if self._origin_rec is None:
            raise RobotError("replay not started")
        return self._origin_rec

    @property
    def truncated(self) -> bool:
        """The recording was cut short (its writer killed, or the file truncated)."""
        return self._reader.truncated

    def finished(self) -> bool:
        return self._exhausted and self._next is None

    def position_s(self) -> float:
        """Recording time handed over so far, from its first message."""
        return self._position_ns / 1e9

    # ----- time -----

    def poll(self, now_ns: int) -> None:
        if self._origin_rec is None:
            self.start()
        assert self._origin_rec is not None
        if self._origin_poll is None:
            self._origin_poll = int(now_ns)
        self._last_poll = int(now_ns)
        target = self._origin_rec + (int(now_ns) - self._origin_poll)
        self._position_ns = max(self._position_ns, target - self._origin_rec)
        while self._next is not None and self._next.log_time_ns <= target:
            self._deliver(self._next)
            self._next = self._read_next()

    def _read_next(self) -> RecordedMessage | None:
        if self._exhausted or self._closed:
            return None
        msg = next(self._messages, None)
        if msg is None:
            self._exhausted = True
        return msg

    def _deliver(self, msg: RecordedMessage) -> None:
        ch = msg.channel
        data, encoding = msg.data, ch.encoding
        if encoding == "cdr":  # format 2 (recording_ros2)
            if "encoding" not in ch.metadata:
                self._deliver_cdr(msg)
                return
            try:
                data, encoding = recording_ros2.unwrap(data, ch.schema), ch.metadata["encoding"]
            except ValueError:
                self.unreadable += 1
                return
        if encoding == RAW_ENCODING:
            device = self._device(ch.metadata)
            if device is not None:
                device.feed(ch.metadata.get("direction", ""), msg.log_time_ns, data)
            return
        decode = _DECODERS.get(ch.topic)
        if decode is None:
            return  # telemetry and other topics are for viewing, not for the robot
        try:
            self._decoded[ch.topic] = decode(json.loads(data))
        except (ValueError, KeyError, TypeError):
            self.unreadable += 1

    def _deliver_cdr(self, msg: RecordedMessage) -> None:
        topic, typename = msg.channel.topic, msg.channel.schema
        decode = _CDR_DECODERS.get((topic, typename))
        if decode is None:
            return
        try:
            reading = decode(recording_ros2.decode(msg.data, typename))
        except Exception:  # rosbags raises what its parser hits on a damaged message
            self.unreadable += 1
            return
        self._decoded[topic] = reading

    def _device(self, meta: dict[str, str]) -> KobukiReplay | HokuyoReplay | None:
        protocol, name = meta.get("protocol", ""), meta.get("device", "")
        if protocol == "kobuki":
            if self._kobuki is None:
                self._kobuki = KobukiReplay(name or "kobuki")
            return self._kobuki
        if protocol == "scip2":
            if self._hokuyo is None:
                self._hokuyo = HokuyoReplay(name or "hokuyo")
            return self._hokuyo
        self.ignored_protocols.add(protocol)
        return None

    def _to_poll_clock(self, stamp_ns: int) -> int:
        assert self._origin_rec is not None and self._origin_poll is not None
        return self._origin_poll + (stamp_ns - self._origin_rec)

    def _mapped_copy(self, kind: str, reading: Any) -> Any:
        """`reading` restamped on the caller's clock (one copy per reading, kept)."""
        if reading is None:
            return None
        cached = self._mapped.get(kind)
        if cached is not None and cached[0] is reading:
            return cached[1]
        copy = dataclasses.replace(reading, stamp_ns=self._to_poll_clock(reading.stamp_ns))
        self._mapped[kind] = (reading, copy)
        return copy

    # ----- readings -----

    def scan(self) -> Scan | None:
        source = self._hokuyo.scan if self._hokuyo is not None else self._decoded.get(TOPIC_SCAN)
        return self._mapped_copy("scan", source)

    def odometry(self) -> Odometry | None:
        if self._kobuki is not None:
            source = self._kobuki.odometry
        else:
            source = self._decoded.get(TOPIC_ODOM)
        return self._mapped_copy("odom", source)

    def safety(self) -> SafetyInputs:
        if self._kobuki is not None:
            source = self._kobuki.safety
        else:
            source = self._decoded.get(TOPIC_SAFETY)
        if source is None or source.stamp_ns == 0:
            return source or SafetyInputs()
        return self._mapped_copy("safety", source)

    def tracks(self) -> Tracks | None:
        return None

    def devices(self) -> list[DeviceStatus]:
        now = (self._origin_rec or 0) + self._position_ns
        out = [d.status(now) for d in (self._kobuki, self._hokuyo) if d is not None]
        state = "finished" if self.finished() else f"t={self.position_s():.1f} s"
        if self.truncated:
            state += ", file cut short"
        out.append(DeviceStatus("replay", not self.finished(), f"{self.path.name} {state}"))
        return out

    def errors(self) -> dict[str, dict[str, int]]:
        """Codec error counts per replayed device (what the live drivers would have counted)."""
        return {d.name: d.errors() for d in (self._kobuki, self._hokuyo) if d is not None}

    # ----- commands -----

    def set_velocity(self, v: float, omega: float) -> None:
        self.commands.append((self._last_poll, float(v), float(omega)))

    def beep(self) -> None:
        self.beeps.append(self._last_poll)
