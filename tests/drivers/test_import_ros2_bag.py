"""`sli-record import-bag` reads ROS 2 bags (rosbag2 folders, sqlite3 and MCAP storage, and a
bag's single storage file) as it reads ROS 1 bags."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from sli.drivers.recording_format import scan_from_json
from sli.drivers.recording_reader import RecordingReader

STORE = get_typestore(Stores.ROS2_JAZZY)
RANGES = [math.inf, math.nan, 0.05, 2.5, -math.inf]


def ros2_bag(folder: Path, storage: StoragePlugin, n: int = 3) -> Path:
    """A real ROS 2 bag written by rosbags' rosbag2 writer, with a String topic beside."""
    types = STORE.types
    with Writer(folder, version=9, storage_plugin=storage) as writer:
        scans = writer.add_connection("/base_scan", "sensor_msgs/msg/LaserScan", typestore=STORE)
        text = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
        for i in range(n):
            stamp = types["builtin_interfaces/msg/Time"](sec=1_700_000_000 + i, nanosec=7)
            msg = types["sensor_msgs/msg/LaserScan"](
                header=types["std_msgs/msg/Header"](stamp=stamp, frame_id="laser"),
                angle_min=-1.0, angle_max=1.0, angle_increment=0.5, time_increment=0.0,
                scan_time=0.1, range_min=0.1, range_max=5.0,
                ranges=np.array(RANGES, np.float32), intensities=np.zeros(0, np.float32),
            )  # fmt: skip
            log_ns = (1_700_000_000 + i) * 10**9 + 100
            writer.write(scans, log_ns, STORE.serialize_cdr(msg, "sensor_msgs/msg/LaserScan"))
            hello = types["std_msgs/msg/String"](data="hello")
            writer.write(text, log_ns, STORE.serialize_cdr(hello, "std_msgs/msg/String"))
    return folder


def import_bag(source: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sli.drivers.record_cli", "import-bag", str(source), str(out)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bag_folder_imports_with_no_returns_kept(tmp_path, storage):
    bag = ros2_bag(tmp_path / "bag", storage)
    out = tmp_path / "scans.mcap"
    result = import_bag(bag, out)
    assert result.returncode == 0, result.stderr
    with RecordingReader(out) as reader:
        recorded = [(m.log_time_ns, json.loads(m.data)) for m in reader.messages()
                    if m.channel.topic == "/scan"]  # fmt: skip
    assert len(recorded) == 3
    for i, (log_ns, msg) in enumerate(recorded):
        scan = scan_from_json(msg)
        assert scan.ranges[0] == np.inf and np.isnan(scan.ranges[[1, 2, 4]]).all()
        assert scan.ranges[3] == 2.5
        assert log_ns == (1_700_000_000 + i) * 10**9 + 100
        assert scan.stamp_ns == (1_700_000_000 + i) * 10**9 + 7


@pytest.mark.parametrize(("storage", "suffix"), [(StoragePlugin.MCAP, "mcap"),
                                                 (StoragePlugin.SQLITE3, "db3")])  # fmt: skip
def test_the_single_storage_file_of_a_ros2_bag_imports_too(tmp_path, storage, suffix):
    bag = ros2_bag(tmp_path / "bag", storage, n=2)
    [storage_file] = bag.glob(f"*.{suffix}")
    out = tmp_path / "scans.mcap"
    assert import_bag(storage_file, out).returncode == 0
    with RecordingReader(out) as reader:
        assert sum(m.channel.topic == "/scan" for m in reader.messages()) == 2


def test_a_folder_that_is_no_bag_is_one_line(tmp_path):
    empty = tmp_path / "not_a_bag"
    empty.mkdir()
    result = import_bag(empty, tmp_path / "x.mcap")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert "is not a readable ROS 2 bag" in result.stderr
    assert not (tmp_path / "x.mcap").exists()
