"""`sli-track FILE`: people from the laser scans of a file, one JSON line per scan.

    sli-track FILE [--topic /scan] [--summary] [--classifier real|sim|FILE]

FILE is a ROS 1 bag or ROS 2 bag folder with a sensor_msgs/LaserScan topic (read with
`rosbags`), a CARMEN log (plain or gzip, its FLASER lines) or an MCAP recording of ours. Each
line is `{"t": s, "legs": [[x, y], ...], "people": [{"id", "x", "y", "vx", "vy"}, ...]}`: legs
in the laser frame, people in the odometry frame when the file has odometry (a ROS
nav_msgs/Odometry topic, the CARMEN odometry, our `/odom`), else in the laser frame.
`--summary` prints one JSON object with counts and per-scan timing instead.

Bad input (a missing, unreadable or damaged file, no scan topic, a bad --classifier): one line
on stderr naming what the file has where that helps, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sli.options.parser import OneLineParser
from sli.perception.classifier import ClassifierError, load_classifier
from sli.perception.detector import LegDetector
from sli.perception.pipeline import PeoplePerception

Pose = tuple[float, float, float]
ScanItem = tuple[float, np.ndarray, np.ndarray, Pose | None]
ODOM_TYPES = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")


class TrackError(Exception):
    """Bad input: one line for users."""


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def read_ros(path: Path, topic: str | None) -> Iterator[ScanItem]:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise TrackError(
            "reading ROS bags needs the rosbags package (pip install rosbags)"
        ) from None
    from sli.drivers.importers import LASER_SCAN_TYPES, error_line, scan_from_ros

    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC))
        reader.open()
    except Exception as exc:  # rosbags raises its own errors, and OS errors, on bad files
        raise TrackError(f"{path} is not a readable ROS bag: {error_line(exc)}") from None
    try:
        scans = sorted({c.topic for c in reader.connections if c.msgtype in LASER_SCAN_TYPES})
        topic = _pick(path, topic, scans, sorted({c.topic for c in reader.connections}))
        odoms = sorted({c.topic for c in reader.connections if c.msgtype in ODOM_TYPES})
        wanted = [c for c in reader.connections if c.topic == topic or c.topic in odoms[:1]]
        pose: Pose | None = None
        messages = reader.messages(connections=wanted)
        while True:
            try:
                conn, bag_ns, raw = next(messages)
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic != topic:
                    p = msg.pose.pose
                    pose = (p.position.x, p.position.y, _yaw(p.orientation))
                    continue
                scan = scan_from_ros(msg, bag_ns)
            except StopIteration:
                break
            except Exception as exc:  # a damaged chunk or message, whatever rosbags makes of it
                raise TrackError(f"{path}: damaged message: {error_line(exc)}") from None
            yield scan.stamp_ns * 1e-9, scan.ranges, scan.angles, pose
    finally:
        reader.close()


def read_carmen_log(path: Path) -> Iterator[ScanItem]:
    from sli.drivers.importers import ImportFailed, carmen_angles, read_carmen

    others: set[str] = set()
    scans = 0
    try:
        for record in read_carmen(path):
            if isinstance(record, str):
                others.add(record)
                continue
            scans += 1
            angles = carmen_angles(len(record.ranges))
            yield record.stamp_s, record.ranges, angles, record.odom
    except ImportFailed as exc:
        raise TrackError(str(exc)) from None
    if not scans:
        kinds = ", ".join(sorted(others)) or "no records"
        raise TrackError(f"{path} has no laser scans (FLASER records); it has {kinds}")


def read_mcap(path: Path, topic: str | None) -> Iterator[ScanItem]:
    from sli.drivers.recording_format import (
        TOPIC_ODOM,
        TOPIC_SCAN,
        RecordingError,
        odometry_from_json,
        scan_from_json,
    )
    from sli.drivers.recording_reader import RecordingReader

    topic = topic or TOPIC_SCAN
    pose: Pose | None = None
    seen = False
    try:
        with RecordingReader(path) as reader:
            for msg in reader.messages():
                name = msg.channel.topic
                if name == TOPIC_ODOM:
                    o = odometry_from_json(json.loads(msg.data))
                    pose = (o.x, o.y, o.yaw)
                elif name == topic:
                    seen = True
                    scan = scan_from_json(json.loads(msg.data))
                    yield scan.stamp_ns * 1e-9, scan.ranges, scan.angles, pose
            if not seen:
                topics = sorted({c.topic for c in reader.channels.values()})
                _pick(path, topic, [t for t in topics if t == TOPIC_SCAN], topics)
    except (RecordingError, ValueError, KeyError) as exc:
        raise TrackError(f"{path}: {exc}") from None


def _pick(path: Path, topic: str | None, scans: list[str], topics: list[str]) -> str:
    if not scans:
        raise TrackError(f"{path} has no laser scan topic (it has {', '.join(topics) or 'none'})")
    if topic is None:
        if len(scans) > 1:
            raise TrackError(f"{path} has several scan topics ({', '.join(scans)}): pick --topic")
        return scans[0]
    if topic not in scans:
        raise TrackError(f"{path} has no scan topic {topic} (it has {', '.join(scans)})")
    return topic


def read_scans(path: Path, topic: str | None) -> Iterator[ScanItem]:
    if not path.exists():
        raise TrackError(f"{path}: no such file")
    if path.is_file():
        with path.open("rb") as f:
            head = f.read(8)
        if head.startswith(b"\x89MCAP"):
            return read_mcap(path, topic)
        if not head.startswith(b"#ROSBAG") and (head.startswith(b"\x1f\x8b") or head.isascii()):
            return read_carmen_log(path)
    return read_ros(path, topic)


def _line(t: float, frame) -> str:
    people = [
        {"id": int(i), "x": round(x, 3), "y": round(y, 3), "vx": round(vx, 3), "vy": round(vy, 3)}
        for i, (x, y), (vx, vy) in zip(
            frame.tracks.ids.tolist(),
            frame.tracks.positions.tolist(),
            frame.tracks.velocities.tolist(),
            strict=True,
        )
    ]
    legs = [[round(x, 3), round(y, 3)] for x, y in frame.legs.positions.tolist()]
    return json.dumps({"t": round(t, 6), "legs": legs, "people": people})


def run(args: argparse.Namespace) -> None:
    try:
        classifier = load_classifier(args.classifier)
    except ClassifierError as exc:
        raise TrackError(str(exc)) from None
    perception = PeoplePerception(LegDetector(classifier))
    ids: set[int] = set()
    odom = 0
    for t, ranges, angles, pose in read_scans(Path(args.file), args.topic):
        frame = perception.update(ranges, angles, t, pose)
        odom += pose is not None
        ids.update(frame.tracks.ids.tolist())
        if not args.summary:
            print(_line(t, frame))
    summary = perception.stats.summary()
    summary |= {"scans_with_odometry": odom, "people_ids": len(ids)}
    if args.summary:
        print(json.dumps(summary))


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="sli-track", description=__doc__.split("\n")[0])
    p.add_argument("file", help="ROS bag, CARMEN log or MCAP recording")
    p.add_argument("--topic", help="LaserScan topic (default: the only one; /scan in MCAP)")
    p.add_argument("--summary", action="store_true", help="counts and timing only")
    p.add_argument(
        "--classifier",
        default="real",
        metavar="real|sim|FILE",
        help="leg classifier: the bundled one for real lasers (default), the one for the "
        "simulator's, or a file",
    )
    args = p.parse_args(argv)
    try:
        run(args)
    except TrackError as exc:
        print(f"sli-track: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
