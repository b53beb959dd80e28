"""Format 2 recordings (the ROS 2 profile): what a ROS 2 bag reader sees in them, epoch log
times, NaN and +inf intact, every channel CDR, and replay of what they hold."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from sli.drivers.base import Odometry, Scan
from sli.drivers.recording import Recorder
from sli.drivers.replay_robot import ReplayRobot

Y2020_NS = 1_577_836_800 * 10**9
ANGLES = np.linspace(-2.0, 2.0, 401).astype(np.float32)


def a_scan(stamp_ns: int) -> Scan:
    ranges = np.linspace(0.5, 9.0, 401).astype(np.float32)
    ranges[5:9] = np.inf  # no return
    ranges[20:23] = np.nan  # invalid
    return Scan(ranges, ANGLES, stamp_ns, 0.02, 30.0)


def write_file(path: Path, raw: bool = True) -> tuple[list[Scan], list[Odometry]]:
    start = time.monotonic_ns()
    scans = [a_scan(start + i * 25_000_000) for i in range(10)]
    odoms = [Odometry(0.1 * i, 0.0, 0.2, 0.1, 0.0, start + i * 20_000_000) for i in range(10)]
    with Recorder(path, profile="ros2", laser_frame="laser_link") as recorder:
        tap = recorder.raw_tap("hokuyo")
        for scan, odom in zip(scans, odoms, strict=True):
            recorder.write_scan(scan)
            recorder.write_odometry(odom)
            if raw:  # (a replay would decode the laser from these instead of /scan)
                tap("rx", scan.stamp_ns, b"\x00\n\xffbytes as read")
        recorder.write_message("/sli/events", start, {"kind": "test", "value": 1})
    return scans, odoms


def test_a_ros2_bag_reader_reads_the_file_with_nan_and_inf_intact(tmp_path):
    path = tmp_path / "run.mcap"
    scans, _ = write_file(path)
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([path], default_typestore=store) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/scan"] == "sensor_msgs/msg/LaserScan"
        assert types["/odom"] == "nav_msgs/msg/Odometry"
        assert types["/tf"] == "tf2_msgs/msg/TFMessage"
        assert types["/hokuyo/raw/rx"] == "std_msgs/msg/UInt8MultiArray"
        assert types["/sli/events"] == "std_msgs/msg/String"
        read_scans, raw, events = [], [], []
        for connection, log_time, data in reader.messages():
            assert log_time > Y2020_NS  # UNIX epoch, not the host's monotonic clock
            msg = reader.deserialize(data, connection.msgtype)
            if connection.topic == "/scan":
                read_scans.append(msg)
            elif connection.topic == "/hokuyo/raw/rx":
                raw.append(bytes(msg.data))
            elif connection.topic == "/sli/events":
                events.append(json.loads(msg.data))
    assert len(read_scans) == len(scans)
    for msg, scan in zip(read_scans, scans, strict=True):
        assert msg.header.frame_id == "laser_link"
        assert np.array_equal(np.isposinf(msg.ranges), np.isposinf(scan.ranges))
        assert np.array_equal(np.isnan(msg.ranges), np.isnan(scan.ranges))
        ok = np.isfinite(scan.ranges)
        assert np.array_equal(msg.ranges[ok], scan.ranges[ok])
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec > Y2020_NS
    assert raw == [b"\x00\n\xffbytes as read"] * 10
    assert events == [{"kind": "test", "value": 1}]


def test_every_channel_is_cdr_and_publish_time_keeps_the_host_stamp(tmp_path):
    path = tmp_path / "run.mcap"
    scans, _ = write_file(path)
    with path.open("rb") as file:
        reader = make_reader(file)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        raw = next(c for c in summary.channels.values() if c.topic == "/hokuyo/raw/rx")
        assert raw.metadata["protocol"] == "scip2"
        assert raw.metadata["encoding"] == "application/octet-stream"
        stamps = [m.publish_time for _, c, m in reader.iter_messages() if c.topic == "/scan"]
        in_file_order = [(m.log_time, m.publish_time)
                         for _, _, m in reader.iter_messages(log_time_order=False)]  # fmt: skip
    assert stamps == [s.stamp_ns for s in scans]
    # One clock offset for the whole file, and log times that never go back: the event, written
    # last but stamped first, takes the log time of the message before it.
    offset = in_file_order[0][0] - in_file_order[0][1]
    assert abs(offset - (time.time_ns() - time.monotonic_ns())) < 5e9
    previous = 0
    for log_time, publish_time in in_file_order:
        assert log_time == max(publish_time + offset, previous)
        previous = log_time
    assert in_file_order[-1][0] > in_file_order[-1][1] + offset  # the event was moved


def test_replay_reads_format_2(tmp_path):
    path = tmp_path / "run.mcap"
    scans, odoms = write_file(path, raw=False)
    robot = ReplayRobot(path)
    robot.start()
    now, seen, poses = 10**12, [], []
    while not robot.finished():
        robot.poll(now)
        scan, odom = robot.scan(), robot.odometry()
        if scan is not None and (not seen or scan.stamp_ns != seen[-1].stamp_ns):
            seen.append(scan)
        if odom is not None and (not poses or odom.stamp_ns != poses[-1].stamp_ns):
            poses.append(odom)
        now += 5_000_000
    robot.close()
    assert robot.unreadable == 0
    assert len(seen) == len(scans)
    for again, scan in zip(seen, scans, strict=True):
        assert np.array_equal(np.isposinf(again.ranges), np.isposinf(scan.ranges))
        assert np.array_equal(np.isnan(again.ranges), np.isnan(scan.ranges))
        assert np.allclose(again.angles, scan.angles, atol=1e-6)
    assert [round(p.x, 6) for p in poses] == [round(o.x, 6) for o in odoms]
    assert math.isclose(poses[0].yaw, 0.2)
    # readings keep their spacing on the caller's clock
    assert [s.stamp_ns - seen[0].stamp_ns for s in seen] == [
        s.stamp_ns - scans[0].stamp_ns for s in scans
    ]


def test_the_runtime_records_tracks_goal_maps_beep_and_commands(tmp_path):
    path = tmp_path / "run.mcap"
    result = subprocess.run(
        [sys.executable, "-m", "sli.runtime.cli", "--robot", "sim", "--fast", "--duration", "3",
         "--no-telemetry", "--quiet", "--record", str(path)],
        capture_output=True, text=True, timeout=180, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([path], default_typestore=store) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        last = {}
        for connection, log_time, data in reader.messages():
            assert log_time > Y2020_NS
            last[connection.topic] = reader.deserialize(data, connection.msgtype)
    for topic in ("/scan", "/odom", "/tf", "/tf_static", "/goal", "/sli/people",
                  "/sli/people_markers", "/sli/sensor_map", "/sli/beep", "/cmd_vel",
                  "/sli/state", "/sli/events"):  # fmt: skip
        assert counts.get(topic, 0) > 0, topic
    assert 4 <= counts["/sli/sensor_map"] <= 8  # 2 Hz over 3 s
    assert last["/goal"].header.frame_id == "odom"
    assert last["/tf_static"].transforms[0].child_frame_id == "laser"
    assert last["/sli/sensor_map"].info.width == 48
    assert len(last["/sli/people"].people) > 0  # the simulator's crowd
