"""Record devices and readings into an MCAP file that survives a crash.

`Recorder` is what the runtime and `sli-record` use: thread-safe, it never blocks a caller on
the disk (device taps run in the drivers' I/O threads), and it keeps the file readable at all
times: chunks are small (64 KiB) and the open chunk is also closed, written and fsync'ed every
`flush_interval_s`, so a killed process loses at most that much; `close()` writes the summary
and footer (indexes for fast seeking). `RecordingWriter` is the same file format written
synchronously from one thread (the importers use it). `ReadingsRecorder` writes a robot's
readings when they change.

    recorder = Recorder("run.mcap", metadata={"source": "sli-runtime"})
    kobuki = KobukiDriver(port, raw_tap=recorder.raw_tap("kobuki"))
    ...
    recorder.write_message("/telemetry/state", now_ns, {"v": 0.3})
    recorder.close()  # on SIGTERM too
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, IndexType, Writer

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan
from sli.drivers.recording_format import (
    DEVICE_PROTOCOLS,
    DIRECTIONS,
    FORMAT_VERSION,
    JSON_ENCODING,
    JSON_SCHEMA_ENCODING,
    METADATA_NAME,
    RAW_ENCODING,
    TOPIC_DEVICES,
    TOPIC_ODOM,
    TOPIC_SAFETY,
    TOPIC_SCAN,
    TOPIC_TF,
    RecordingError,
    devices_json,
    dumps,
    odometry_json,
    raw_topic,
    safety_json,
    scan_json,
    schema_bytes,
    transform_json,
)

log = logging.getLogger(__name__)

RawTap = Callable[[str, int, bytes], None]  # the drivers' tap: ("rx" | "tx", host ns, bytes)

CHUNK_SIZE = 64 * 1024
FLUSH_INTERVAL_S = 0.5
MAX_QUEUED_BYTES = 32 * 1024 * 1024  # about 4 min of a UTM-30LX: the disk has stalled for good


def _default_schema(topic: str) -> str:
    """`/telemetry/state` → `sli.telemetry.state`."""
    return "sli." + topic.strip("/").replace("/", ".")


class RecordingWriter:
    """The sli recording layout on one MCAP file, written from a single thread. Channels and
    schemas are registered when first used, so every chunk is self-describing up to the cut."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: dict[str, str] | None = None,
        chunk_size: int = CHUNK_SIZE,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        fsync: bool = True,
        overwrite: bool = False,
        profile: str = "",
        laser_frame: str = "laser",
    ) -> None:
        """`profile="ros2"`: format 2 (`recording_ros2`): readings in CDR, epoch log times."""
        self.path = Path(path)
        self.profile = profile
        self.laser_frame = laser_frame
        # host clock -> UNIX epoch, for the log times of format 2 (format 1 keeps host time)
        self.epoch_offset_ns = time.time_ns() - time.monotonic_ns() if profile else 0
        self._last_log_time = 0
        try:
            self._file: IO[bytes] = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        except FileExistsError:
            raise RecordingError(f"{self.path} exists; not overwriting a recording") from None
        except OSError as e:
            raise RecordingError(f"cannot create {self.path}: {e.strerror or e}") from None
        # No chunk or message indexes in the summary: mcap's writer would keep every chunk's
        # index in memory until close (about 3 KB a chunk here, 20 MB an hour at two chunks a
        # second), and every reader of ours walks the file in order. The summary still lists
        # channels, schemas, statistics and the metadata.
        self._mcap = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            index_types=IndexType.METADATA,
        )
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._last_flush = time.monotonic()
        self._unflushed = False
        self._closed = False
        self.messages = 0
        self.bytes = 0
        info = {
            "format_version": "2" if profile else FORMAT_VERSION,
            "started_monotonic_ns": str(time.monotonic_ns()),
            "started_unix_ns": str(time.time_ns()),
            "host": socket.gethostname(),
            **(metadata or {}),
        }
        try:
            self._mcap.start(profile=profile, library="sli.drivers.recording")
            self._mcap.add_metadata(METADATA_NAME, info)
            self.flush()
        except OSError as e:
            self._file.close()
            raise RecordingError(f"cannot write {self.path}: {e.strerror or e}") from None

    # ------------------------------------------------------------------ messages

    def write(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes,
        *,
        encoding: str = JSON_ENCODING,
        schema: str | None = None,
        channel_metadata: dict[str, str] | None = None,
    ) -> None:
        """One message; the channel is made on the first message of `topic`."""
        if log_time_ns < 0:
            raise ValueError(f"log time {log_time_ns} ns is before the epoch")
        if self.profile and encoding != "cdr":  # format 2: every channel CDR, for ros2 bag
            from sli.drivers import recording_ros2

            meta = {**(channel_metadata or {}), "encoding": encoding, "schema": schema or ""}
            data, schema = recording_ros2.wrap(encoding, data)
            encoding, channel_metadata = "cdr", meta
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._register(topic, encoding, schema, channel_metadata or {})
        seq = self._sequence[channel] = self._sequence[channel] + 1
        log_time = log_time_ns + self.epoch_offset_ns
        if self.profile:
            # Format 2 has no indexes (see __init__), and rosbags reads an unindexed file only
            # if its log times never decrease: a message stamped before the last one written
            # (another thread's, a moment earlier) takes that one's log time.
            log_time = self._last_log_time = max(log_time, self._last_log_time)
        # publish_time keeps the host stamp where the log time is on the epoch (format 2)
        self._mcap.add_message(channel, log_time, data, log_time_ns, seq)
        self.messages += 1
        self.bytes += len(data)
        self._unflushed = True

    def write_ros2(self, topic: str, log_time_ns: int, msg: Any) -> None:
        """A ROS 2 message (a rosbags object) in CDR, with its `ros2msg` schema."""
        from sli.drivers import recording_ros2

        self.write(topic, log_time_ns, recording_ros2.encode(msg), encoding="cdr",
                   schema=msg.__msgtype__)  # fmt: skip

    def _register(self, topic: str, encoding: str, schema: str | None, meta: dict[str, str]) -> int:
        schema_id = 0
        if schema is not None:
            schema_id = self._schemas.get(schema, 0)
            if not schema_id:
                schema_id = self._register_schema(schema, encoding)
                self._schemas[schema] = schema_id
        channel = self._mcap.register_channel(topic, encoding, schema_id, meta)
        self._channels[topic] = channel
        self._sequence[channel] = 0
        return channel

    def _register_schema(self, name: str, encoding: str) -> int:
        if encoding == "cdr":
            from sli.drivers import recording_ros2

            return self._mcap.register_schema(name, "ros2msg", recording_ros2.schema(name))
        return self._mcap.register_schema(name, JSON_SCHEMA_ENCODING, schema_bytes(name))

    def write_raw(
        self, device: str, direction: str, stamp_ns: int, data: bytes, protocol: str
    ) -> None:
        meta = {"device": device, "direction": direction, "protocol": protocol}
        self.write(
            raw_topic(device, direction),
            stamp_ns,
            data,
            encoding=RAW_ENCODING,
            channel_metadata=meta,
        )

    def write_scan(
        self, scan: Scan, *, log_time_ns: int | None = None, topic: str = TOPIC_SCAN
    ) -> None:
        stamp = scan.stamp_ns if log_time_ns is None else log_time_ns
        if self.profile:
            from sli.drivers import recording_ros2

            epoch = scan.stamp_ns + self.epoch_offset_ns
            self.write_ros2(
                topic, stamp, recording_ros2.scan_message(scan, epoch, self.laser_frame)
            )
            return
        self.write(topic, stamp, dumps(scan_json(scan)), schema="foxglove.LaserScan")

    def write_odometry(self, odom: Odometry, *, log_time_ns: int | None = None) -> None:
        """`/odom` (the reading) and `/tf` (odom -> base_link, for Foxglove's 3D panel)."""
        stamp = odom.stamp_ns if log_time_ns is None else log_time_ns
        if self.profile:
            from sli.drivers import recording_ros2

            odom_msg, tf = recording_ros2.odometry_messages(
                odom, odom.stamp_ns + self.epoch_offset_ns
            )
            self.write_ros2(TOPIC_ODOM, stamp, odom_msg)
            self.write_ros2(TOPIC_TF, stamp, tf)
            return
        self.write(TOPIC_ODOM, stamp, dumps(odometry_json(odom)), schema="sli.Odometry")
        self.write(TOPIC_TF, stamp, dumps(transform_json(odom)), schema="foxglove.FrameTransform")

    def write_safety(self, safety: SafetyInputs, *, log_time_ns: int | None = None) -> None:
        stamp = safety.stamp_ns if log_time_ns is None else log_time_ns
        self.write(TOPIC_SAFETY, stamp, dumps(safety_json(safety)), schema="sli.SafetyInputs")

    def write_devices(
        self, stamp_ns: int, devices: list[DeviceStatus], counters: dict[str, Any] | None = None
    ) -> None:
        data = dumps(devices_json(stamp_ns, devices, counters))
        self.write(TOPIC_DEVICES, stamp_ns, data, schema="sli.Devices")

    # ------------------------------------------------------------------ file

    def maybe_flush(self) -> None:
        """Close the open chunk if it is older than the flush interval (bounds crash loss)."""
        if self._unflushed and time.monotonic() - self._last_flush >= self._flush_interval_s:
            self.flush()

    def flush(self) -> None:
        self._mcap.flush()  # closes the open chunk and flushes Python's buffer
        # mcap 1.6 keeps each chunk's index even when the summary leaves them out: let them go
        kept = getattr(self._mcap, "_Writer__chunk_indices", None)
        if kept is not None:
            kept.clear()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()
        self._unflushed = False

    def close(self) -> None:
        """Write the summary and footer and close the file. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
            if self._fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def abandon(self) -> None:
        """Close the file without finishing it (after a write error)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(OSError):
                self._file.close()


@dataclass(frozen=True)
class RecorderStats:
    messages: int  # written to the file
    bytes: int  # message payload bytes written
    queued: int  # waiting for the writer thread
    dropped: int  # refused: queue full, or after close or a write error
    rejected: int  # a reading that could not be encoded (a bug upstream; logged once)
    error: str | None  # why writing stopped, one line


class Recorder:
    """Thread-safe recorder: callers enqueue, one writer thread owns the file.

    A queue that outgrows `max_queued_bytes` (the disk stalled) drops new messages and counts
    them instead of growing without bound. A write error (disk full) stops the writing, keeps
    what was flushed readable and is reported by `stats().error` and by `close()`.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: dict[str, str] | None = None,
        chunk_size: int = CHUNK_SIZE,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        fsync: bool = True,
        overwrite: bool = False,
        max_queued_bytes: int = MAX_QUEUED_BYTES,
        profile: str = "",
        laser_frame: str = "laser",
    ) -> None:
        self.path = Path(path)
        self._writer = RecordingWriter(
            path,
            metadata=metadata,
            chunk_size=chunk_size,
            flush_interval_s=flush_interval_s,
            fsync=fsync,
            overwrite=overwrite,
            profile=profile,
            laser_frame=laser_frame,
        )
        self.profile = profile
        self._max_queued = max_queued_bytes
        self._queue: deque[tuple[int, Callable[[RecordingWriter], None]]] = deque()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._queued_bytes = 0
        self._dropped = 0
        self._rejected = 0
        self._error: str | None = None
        self._closing = False
        self._poll_s = min(0.05, flush_interval_s / 4)
        self._device_taps: dict[str, RawTap] = {}
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ callers

    def raw_tap(self, device: str, protocol: str | None = None) -> RawTap:
        """The tap to give a driver: records every byte it reads (rx) and writes (tx) on
        `/<device>/raw/<direction>`. `protocol` names the codec replay needs; it defaults to
        the device's ("kobuki" → kobuki, "hokuyo" → scip2)."""
        proto = protocol or DEVICE_PROTOCOLS.get(device)
        if proto is None:
            known = ", ".join(DEVICE_PROTOCOLS)
            raise ValueError(f"device {device!r} needs a protocol (known devices: {known})")

        def tap(direction: str, stamp_ns: int, data: bytes) -> None:
            if direction not in DIRECTIONS:
                raise ValueError(f"raw tap direction must be rx or tx, got {direction!r}")
            chunk = bytes(data)
            self._submit(
                len(chunk), lambda w: w.write_raw(device, direction, stamp_ns, chunk, proto)
            )

        return tap

    def device_tap(self, device: str, direction: str, stamp_ns: int, data: bytes) -> None:
        """`raw_tap` for several devices in one callable (TurtleBot's `DeviceTap`):
        `TurtleBot(kobuki_port, hokuyo_port, raw_tap=recorder.device_tap)`."""
        tap = self._device_taps.get(device)
        if tap is None:
            tap = self._device_taps.setdefault(device, self.raw_tap(device))
        tap(direction, stamp_ns, data)

    def write_message(self, topic: str, stamp_ns: int, obj: Any, schema: str | None = None) -> None:
        """A JSON message (telemetry, events). `obj` is encoded here, so the caller may reuse
        it; ValueError for what JSON cannot hold (NaN: use None). `schema` names its JSON
        schema (default `sli.<topic>`, a plain object schema)."""
        data = dumps(obj)
        name = schema or _default_schema(topic)
        self._submit(len(data), lambda w: w.write(topic, stamp_ns, data, schema=name))

    def epoch_ns(self, stamp_ns: int) -> int:
        """A host stamp on the file's log-time clock (the epoch in format 2)."""
        return stamp_ns + self._writer.epoch_offset_ns

    def write_ros2(self, topic: str, stamp_ns: int, msg: Any, size: int = 200) -> None:
        """A ROS 2 message (format 2), serialised on the writer thread: `msg` must not change."""
        self._submit(size, lambda w: w.write_ros2(topic, stamp_ns, msg))

    def write_scan(self, scan: Scan, *, log_time_ns: int | None = None) -> None:
        self._submit(8 * len(scan.ranges), lambda w: w.write_scan(scan, log_time_ns=log_time_ns))

    def write_odometry(self, odom: Odometry, *, log_time_ns: int | None = None) -> None:
        self._submit(200, lambda w: w.write_odometry(odom, log_time_ns=log_time_ns))

    def write_safety(self, safety: SafetyInputs, *, log_time_ns: int | None = None) -> None:
        self._submit(100, lambda w: w.write_safety(safety, log_time_ns=log_time_ns))

    def write_devices(
        self, stamp_ns: int, devices: list[DeviceStatus], counters: dict[str, Any] | None = None
    ) -> None:
        devices = list(devices)
        self._submit(200, lambda w: w.write_devices(stamp_ns, devices, counters))

    def stats(self) -> RecorderStats:
        with self._lock:
            return RecorderStats(
                messages=self._writer.messages,
                bytes=self._writer.bytes,
                queued=len(self._queue),
                dropped=self._dropped,
                rejected=self._rejected,
                error=self._error,
            )

    def close(self) -> None:
        """Write what is queued, finish the file (summary, footer) and stop the writer thread.
        Raises RecordingError if writing failed at any point. Safe to call twice."""
        with self._lock:
            self._closing = True
        self._wake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        if self._error is not None:
            raise RecordingError(f"recording {self.path}: {self._error}")

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ writer thread

    def _submit(self, size: int, job: Callable[[RecordingWriter], None]) -> None:
        with self._lock:
            if self._closing or self._error or self._queued_bytes + size > self._max_queued:
                self._dropped += 1
                return
            self._queued_bytes += size
            self._queue.append((size, job))

    def _run(self) -> None:
        writer = self._writer
        try:
            while True:
                with self._lock:
                    closing = self._closing
                busy = self._drain(writer)
                if closing and not self._queue:
                    break
                writer.maybe_flush()
                if not busy:
                    self._wake.wait(self._poll_s)
                    self._wake.clear()
            writer.close()
        except OSError as e:
            self._fail(f"write failed: {e.strerror or e}")
            writer.abandon()

    def _drain(self, writer: RecordingWriter) -> bool:
        busy = False
        while self._queue:
            size, job = self._queue.popleft()
            with self._lock:
                self._queued_bytes -= size
            busy = True
            try:
                job(writer)
            except (ValueError, TypeError):  # a reading JSON cannot hold: drop it, go on
                with self._lock:
                    self._rejected += 1
                    first = self._rejected == 1
                if first:
                    log.exception("recorder: a message could not be encoded (further only counted)")
        return busy

    def _fail(self, reason: str) -> None:
        log.error("recorder %s: %s", self.path, reason)
        with self._lock:
            self._error = reason
            self._dropped += len(self._queue)
            self._queue.clear()
            self._queued_bytes = 0


class ReadingsRecorder:
    """Writes a robot's readings when they are new: scans and odometry when their stamp
    changes, safety inputs when a value changes (and once a second), device status once a
    second. The loop calls `update` each tick with what it read; `sli-record` polls."""

    def __init__(self, recorder: Recorder, period_s: float = 1.0) -> None:
        self._recorder = recorder
        self._period_ns = int(period_s * 1e9)
        self._scan_ns: int | None = None
        self._odom_ns: int | None = None
        self._safety: SafetyInputs | None = None
        self._safety_ns = 0
        self._devices_ns: int | None = None
        self.scans = 0  # scans written so far

    def update(
        self,
        now_ns: int,
        *,
        scan: Scan | None = None,
        odometry: Odometry | None = None,
        safety: SafetyInputs | None = None,
        devices: list[DeviceStatus] | None = None,
        counters: dict[str, Any] | None = None,
    ) -> None:
        # log time = when the robot had the reading (replay hands it over then), never before
        # its measurement stamp
        rec = self._recorder
        if scan is not None and scan.stamp_ns != self._scan_ns:
            self._scan_ns = scan.stamp_ns
            rec.write_scan(scan, log_time_ns=max(now_ns, scan.stamp_ns))
            self.scans += 1
        if odometry is not None and odometry.stamp_ns != self._odom_ns:
            self._odom_ns = odometry.stamp_ns
            rec.write_odometry(odometry, log_time_ns=max(now_ns, odometry.stamp_ns))
        if safety is not None and (
            self._safety is None
            or _safety_values(safety) != _safety_values(self._safety)
            or now_ns - self._safety_ns >= self._period_ns
        ):
            self._safety, self._safety_ns = safety, now_ns
            rec.write_safety(safety, log_time_ns=max(now_ns, safety.stamp_ns))
        if devices is not None and (
            self._devices_ns is None or now_ns - self._devices_ns >= self._period_ns
        ):
            self._devices_ns = now_ns
            rec.write_devices(now_ns, devices, counters)


def _safety_values(s: SafetyInputs) -> tuple[int, int, int, float | None]:
    return s.bumper, s.cliff, s.wheel_drop, s.battery_v
