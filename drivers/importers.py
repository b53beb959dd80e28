"""Import public laser logs into replay files: ROS 1 and ROS 2 bags and CARMEN logs.

- ROS 1 bag, ROS 2 bag (a rosbag2 folder, or one of its `.mcap` / `.db3` files) (`rosbags`):
  every `sensor_msgs/LaserScan` of one topic → `/scan`; +inf stays
  "no return" (REP 117), other non-finite ranges and those outside [range_min, range_max]
  become invalid (NaN). Log time = the bag's
  receive time, stamp = the header's acquisition time.
- CARMEN log (plain or gzip): every `FLASER n r1..rn x y θ odom_x odom_y odom_θ ts host
  logger_ts` line → `/scan` (n beams over 180° from −90°, readings beyond `max_range_m` are
  "no return" → +inf; SICK scanners write ≈ 81.9 m for them) and `/odom` (the odometry pose of
  the line, velocities from consecutive poses). Log time = logger_ts, stamp = ts. Other message
  types (ODOM, PARAM, RLASER, …) are counted and skipped: the FLASER lines carry the odometry
  that belongs to each scan.

The output appears only when complete (written to a temporary file, then renamed); bad input
raises ImportFailed with a one-line reason.
"""

from __future__ import annotations

import contextlib
import gzip
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sli.drivers.base import Odometry, Scan
from sli.drivers.recording import RecordingWriter
from sli.drivers.recording_format import RecordingError
from sli.spec import wrap_angle

LASER_SCAN_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/LaserScan")
CARMEN_FOV = math.pi  # FLASER: n beams over 180°, the first at −90°
CARMEN_MAX_RANGE_M = 80.0  # the LMS 2xx's specified maximum range; its no-return value is above


class ImportFailed(ValueError):
    """The input cannot be imported; the message is one line for users."""


@dataclass
class ImportReport:
    output: Path
    scans: int = 0
    odometry: int = 0
    beams: int = 0
    skipped: dict[str, int] = field(default_factory=dict)  # input records not imported, by kind

    def line(self) -> str:
        text = f"{self.output}: {self.scans} scans of {self.beams} beams"
        if self.odometry:
            text += f", {self.odometry} odometry"
        if self.skipped:
            text += ", skipped " + ", ".join(f"{k} {v}" for k, v in sorted(self.skipped.items()))
        return text


def _write_atomically(
    output: str | os.PathLike[str],
    source: str,
    fill: Callable[[RecordingWriter, ImportReport], None],
) -> ImportReport:
    """Run `fill` on a writer to a temporary file next to `output`; rename it on success."""
    out = Path(output)
    if out.is_dir():
        raise ImportFailed(f"{out} is a directory")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    report = ImportReport(out)
    try:
        writer = RecordingWriter(tmp, metadata={"source": source}, fsync=False, overwrite=True)
    except RecordingError as e:
        raise ImportFailed(str(e)) from None
    try:
        fill(writer, report)
        writer.close()
        os.replace(tmp, out)
    except BaseException:
        writer.abandon()
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return report


# ------------------------------------------------------------------------------ ROS bags


def import_ros_bag(
    bag: str | os.PathLike[str], output: str | os.PathLike[str], topic: str | None = None
) -> ImportReport:
    """Import the LaserScan topic `topic` (default: the bag's only LaserScan topic) of a ROS 1
    bag or a ROS 2 bag (its folder, or its one storage file)."""
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import Connection
    from rosbags.typesys import Stores, get_typestore

    path = Path(bag)
    if not path.exists():
        raise ImportFailed(f"{path}: no such file")
    # rosbags' own rule: a `.bag` file is ROS 1, anything else a rosbag2 folder or storage file
    ros2 = path.suffix != ".bag"
    kind = "ROS 2" if ros2 else "ROS 1"
    # the store for bags that do not carry their message definitions
    store = get_typestore(Stores.ROS2_JAZZY if ros2 else Stores.ROS1_NOETIC)
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as e:  # rosbags raises its own errors, and struct/OS errors, on bad files
        raise ImportFailed(f"{path} is not a readable {kind} bag: {error_line(e)}") from None
    try:
        scans = [c for c in reader.connections if c.msgtype in LASER_SCAN_TYPES]
        topics = sorted({c.topic for c in scans})
        if not topics:
            raise ImportFailed(f"{path} has no sensor_msgs/LaserScan topic")
        if topic is None:
            if len(topics) > 1:
                names = ", ".join(topics)
                raise ImportFailed(f"{path} has several LaserScan topics ({names}): pick one")
            topic = topics[0]
        elif topic not in topics:
            names = ", ".join(topics)
            raise ImportFailed(f"{path} has no LaserScan topic {topic} (it has {names})")
        chosen: list[Connection] = [c for c in scans if c.topic == topic]

        def fill(writer: RecordingWriter, report: ImportReport) -> None:
            try:
                for conn, bag_ns, raw in reader.messages(connections=chosen):
                    scan = scan_from_ros(reader.deserialize(raw, conn.msgtype), bag_ns)
                    writer.write_scan(scan, log_time_ns=bag_ns)
                    report.scans += 1
                    report.beams = max(report.beams, len(scan.ranges))
            except ImportFailed:
                raise
            except Exception as e:
                raise ImportFailed(f"{path}: damaged message on {topic}: {error_line(e)}") from None
            if report.scans == 0:
                raise ImportFailed(f"{path}: topic {topic} holds no messages")

        return _write_atomically(output, f"{kind} bag {path.name} {topic}", fill)
    finally:
        reader.close()


def scan_from_ros(msg: object, bag_ns: int) -> Scan:
    """A deserialized sensor_msgs/LaserScan as a Scan (stamped `bag_ns` when its header is 0)."""
    ranges = np.asarray(msg.ranges, dtype=np.float32).copy()  # type: ignore[attr-defined]
    n = len(ranges)
    lo, hi = float(msg.range_min), float(msg.range_max)  # type: ignore[attr-defined]
    # REP 117: +inf is "no return" (free up to range_max) and stays; NaN, -inf ("too close") and
    # readings outside [range_min, range_max] are invalid.
    no_return = np.isposinf(ranges)
    with np.errstate(invalid="ignore"):
        ranges[~np.isfinite(ranges) | (ranges < lo) | (ranges > hi)] = np.nan
    ranges[no_return] = np.inf
    angle_min = float(msg.angle_min)  # type: ignore[attr-defined]
    increment = float(msg.angle_increment)  # type: ignore[attr-defined]
    angles = (angle_min + increment * np.arange(n)).astype(np.float32)
    stamp = msg.header.stamp  # type: ignore[attr-defined]
    stamp_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return Scan(ranges, angles, stamp_ns or bag_ns, lo, hi)


def error_line(e: BaseException) -> str:
    """The first line of an exception's message, for a one-line report."""
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


# ------------------------------------------------------------------------------ CARMEN


@dataclass(frozen=True)
class CarmenScan:
    ranges: np.ndarray  # float32 m, NaN = no return
    pose: tuple[float, float, float]  # x, y, θ (the log's laser pose)
    odom: tuple[float, float, float]  # odometry x, y, θ
    stamp_s: float  # ts
    logger_s: float  # logger_ts


def carmen_angles(beams: int) -> np.ndarray:
    """Beam angles float32 [beams] of a FLASER record."""
    return (-0.5 * CARMEN_FOV + (CARMEN_FOV / beams) * np.arange(beams)).astype(np.float32)


def read_carmen(
    log: str | os.PathLike[str], max_range_m: float = CARMEN_MAX_RANGE_M
) -> Iterator[CarmenScan | str]:
    """FLASER records of a CARMEN log, and the kind of every other record (for counting)."""
    path = Path(log)
    try:
        with path.open("rb") as f:
            gzipped = f.read(2) == b"\x1f\x8b"
        opener = gzip.open if gzipped else open
        with opener(path, "rt", encoding="ascii", errors="strict") as lines:  # type: ignore[operator]
            for number, line in enumerate(lines, 1):
                words = line.split()
                if not words or words[0].startswith("#"):
                    continue
                if words[0] != "FLASER":
                    yield words[0]
                    continue
                yield _flaser(words, number, path, max_range_m)
    except (OSError, EOFError, UnicodeDecodeError, gzip.BadGzipFile) as e:
        raise ImportFailed(f"{path} cannot be read as a CARMEN log: {error_line(e)}") from None


def _flaser(words: list[str], number: int, path: Path, max_range_m: float) -> CarmenScan:
    where = f"{path}:{number}"
    try:
        n = int(words[1])
    except (IndexError, ValueError):
        raise ImportFailed(f"{where}: FLASER line without a beam count") from None
    if n <= 0 or len(words) != n + 11:
        fields = len(words)
        raise ImportFailed(f"{where}: FLASER with {n} beams needs {n + 11} fields, has {fields}")
    try:
        values = [float(w) for w in words[2 : n + 8]]
        stamp_s, logger_s = float(words[n + 8]), float(words[n + 10])
    except ValueError:
        raise ImportFailed(f"{where}: FLASER line with a field that is not a number") from None
    ranges = np.array(values[:n], dtype=np.float32)
    tail = values[n:]
    if not (np.isfinite(ranges).all() and all(map(math.isfinite, [*tail, stamp_s, logger_s]))):
        raise ImportFailed(f"{where}: FLASER line with a non-finite number")
    if stamp_s < 0 or logger_s < 0:
        raise ImportFailed(f"{where}: FLASER timestamp before zero")
    ranges[ranges > max_range_m] = np.inf  # "no return": free up to the range limit
    ranges[ranges <= 0.0] = np.nan
    pose = (tail[0], tail[1], tail[2])
    odom = (tail[3], tail[4], tail[5])
    return CarmenScan(ranges, pose, odom, stamp_s, logger_s)


def import_carmen(
    log: str | os.PathLike[str],
    output: str | os.PathLike[str],
    max_range_m: float = CARMEN_MAX_RANGE_M,
) -> ImportReport:
    path = Path(log)
    if not path.is_file():
        raise ImportFailed(f"{path}: no such file")

    def fill(writer: RecordingWriter, report: ImportReport) -> None:
        previous: Odometry | None = None
        for record in read_carmen(path, max_range_m):
            if isinstance(record, str):
                report.skipped[record] = report.skipped.get(record, 0) + 1
                continue
            angles = carmen_angles(len(record.ranges))
            stamp_ns = round(record.stamp_s * 1e9)
            log_ns = max(round(record.logger_s * 1e9), stamp_ns)
            scan = Scan(record.ranges, angles, stamp_ns, 0.0, max_range_m)
            writer.write_scan(scan, log_time_ns=log_ns)
            odom = _odometry(record.odom, stamp_ns, previous)
            writer.write_odometry(odom, log_time_ns=log_ns)
            previous = odom
            report.scans += 1
            report.odometry += 1
            report.beams = max(report.beams, len(record.ranges))
        if report.scans == 0:
            raise ImportFailed(f"{path} has no FLASER lines")

    return _write_atomically(output, f"CARMEN log {path.name}", fill)


def _odometry(
    pose: tuple[float, float, float], stamp_ns: int, previous: Odometry | None
) -> Odometry:
    """The pose, with v and ω from the previous pose (0 for the first, or without time)."""
    x, y, yaw = pose
    v = omega = 0.0
    if previous is not None and stamp_ns > previous.stamp_ns:
        dt = (stamp_ns - previous.stamp_ns) * 1e-9
        dx, dy = x - previous.x, y - previous.y
        heading = previous.yaw
        v = (dx * math.cos(heading) + dy * math.sin(heading)) / dt
        omega = wrap_angle(yaw - previous.yaw) / dt
    return Odometry(x, y, wrap_angle(yaw), v, omega, stamp_ns)
