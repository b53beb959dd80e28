"""Importers of public laser logs: the real Olin bag and Intel CARMEN log, and bad inputs."""

from __future__ import annotations

import gzip
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from sli.drivers.importers import ImportFailed, import_carmen, import_ros_bag
from sli.drivers.recording_format import odometry_from_json, scan_from_json
from sli.drivers.recording_reader import RecordingReader, summarize

TYPES = get_typestore(Stores.ROS1_NOETIC)
RECORD = (sys.executable, "-m", "sli.drivers.record_cli")


def decoded(path: Path, topic: str) -> list:
    decode = scan_from_json if topic == "/scan" else odometry_from_json
    with RecordingReader(path) as reader:
        return [
            (m.log_time_ns, decode(json.loads(m.data)))
            for m in reader.messages()
            if m.channel.topic == topic
        ]


def test_olin_bag_in_metres_no_returns_as_inf_invalid_as_nan(real_data: Path, tmp_path: Path):
    bag = real_data / "laser" / "olin-urg04lx-lidar.bag"
    out = tmp_path / "olin.mcap"
    report = import_ros_bag(bag, out)
    assert (report.scans, report.beams) == (178, 512)
    scans = decoded(out, "/scan")
    assert len(scans) == 178
    # the same bag read directly: the importer's invalid steps are exactly the bag's
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=TYPES) as reader:
        conns = [c for c in reader.connections if c.topic == "/scan"]
        raw = [
            (t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages(connections=conns)
        ]
    for (log_ns, scan), (bag_ns, msg) in zip(scans, raw, strict=True):
        ranges = np.asarray(msg.ranges)
        no_return = np.isposinf(ranges)
        bad = ~np.isfinite(ranges) | (ranges < msg.range_min) | (ranges > msg.range_max)
        assert np.array_equal(np.isposinf(scan.ranges), no_return)
        assert np.array_equal(np.isnan(scan.ranges), bad & ~no_return)
        assert np.allclose(scan.ranges[~bad], ranges[~bad], atol=1e-5)
        assert log_ns == bag_ns
        assert scan.stamp_ns == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    scan = scans[0][1]
    assert scan.ranges.shape == (512,)
    assert scan.angles[0] == pytest.approx(-math.pi / 2, abs=1e-6)
    assert scan.angles[-1] == pytest.approx(math.radians(89.648), abs=1e-4)
    assert (scan.range_min, scan.range_max) == pytest.approx((0.02, 5.6))
    distances = scan.ranges[np.isfinite(scan.ranges)]
    assert distances.min() > 0.3 and distances.max() <= 5.6
    assert np.isposinf(scan.ranges).any()  # the bag's no-return beams


def test_intel_log_scans_and_odometry(real_data: Path, tmp_path: Path) -> None:
    log = real_data / "laser" / "intel-corrected.log.gz"
    out = tmp_path / "intel.mcap"
    report = import_carmen(log, out)
    assert (report.scans, report.beams, report.odometry) == (910, 180, 910)
    assert report.skipped == {"ODOM": 14541, "NEFF": 910, "PARAM": 2}
    scans = decoded(out, "/scan")
    odometry = decoded(out, "/odom")
    assert len(scans) == len(odometry) == 910
    with gzip.open(log, "rt") as source:  # the log itself, to compare with
        lines = [w.split() for w in source if w.startswith("FLASER")]
    no_return_total = 0
    for (_, scan), (_, odom), words in zip(scans, odometry, lines, strict=True):
        values = np.array(words[2:182], dtype=np.float64)
        no_return = values > 80.0
        assert np.array_equal(np.isposinf(scan.ranges), no_return)
        assert not np.isnan(scan.ranges).any()
        assert np.allclose(scan.ranges[~no_return], values[~no_return], atol=1e-5)
        no_return_total += int(no_return.sum())
        x, y, yaw = (float(w) for w in words[185:188])  # odom_x odom_y odom_θ
        assert (odom.x, odom.y) == (x, y) and -math.pi <= odom.yaw <= math.pi
        assert math.remainder(odom.yaw - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert scan.stamp_ns == odom.stamp_ns == round(float(words[188]) * 1e9)
    assert no_return_total == 4172  # the log writes 81.83 m for "no return"
    first = scans[0][1]
    assert first.angles[0] == pytest.approx(-math.pi / 2, abs=1e-6)
    assert first.angles[1] - first.angles[0] == pytest.approx(math.radians(1.0), abs=1e-6)
    all_ranges = np.concatenate([s.ranges for _, s in scans])
    assert all_ranges[np.isfinite(all_ranges)].max() == pytest.approx(25.38)
    assert odometry[0][1].v == 0.0
    assert any(abs(o.omega) > 0.01 for _, o in odometry)  # velocities from consecutive poses


def _bag(path: Path, topics: dict[str, str], ranges: list[float] | None = None) -> Path:
    """A real ROS 1 bag written by rosbags: one message per topic."""
    with Writer(path) as writer:
        for i, (topic, msgtype) in enumerate(topics.items()):
            conn = writer.add_connection(topic, msgtype, typestore=TYPES)
            if msgtype == "std_msgs/msg/String":
                msg = TYPES.types[msgtype](data="hello")
            else:
                stamp = TYPES.types["builtin_interfaces/msg/Time"](sec=100, nanosec=5)
                header = TYPES.types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="laser")
                msg = TYPES.types[msgtype](
                    header=header,
                    angle_min=-1.0,
                    angle_max=1.0,
                    angle_increment=0.5,
                    time_increment=0.0,
                    scan_time=0.1,
                    range_min=0.1,
                    range_max=5.0,
                    ranges=np.array(ranges or [1.0] * 5, dtype=np.float32),
                    intensities=np.zeros(0, dtype=np.float32),
                )
            writer.write(conn, 100_000_000_000 + i, TYPES.serialize_ros1(msg, msgtype))
    return path


def test_ros_no_return_stays_inf_and_invalid_ranges_become_nan(tmp_path: Path) -> None:
    bag = _bag(
        tmp_path / "s.bag",
        {"/scan": "sensor_msgs/msg/LaserScan"},
        [math.inf, math.nan, 0.05, 6.0, -math.inf],
    )
    import_ros_bag(bag, tmp_path / "s.mcap")
    [(log_ns, scan)] = decoded(tmp_path / "s.mcap", "/scan")
    assert scan.ranges[0] == np.inf and np.isnan(scan.ranges[1:]).all()
    assert np.allclose(scan.angles, [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert (log_ns, scan.stamp_ns) == (100_000_000_000, 100_000_000_005)


def test_bag_topic_choice(tmp_path: Path) -> None:
    two = _bag(
        tmp_path / "two.bag",
        {"/front": "sensor_msgs/msg/LaserScan", "/rear": "sensor_msgs/msg/LaserScan"},
    )
    with pytest.raises(ImportFailed, match=r"several LaserScan topics \(/front, /rear\)"):
        import_ros_bag(two, tmp_path / "a.mcap")
    with pytest.raises(ImportFailed, match="no LaserScan topic /side"):
        import_ros_bag(two, tmp_path / "a.mcap", topic="/side")
    assert import_ros_bag(two, tmp_path / "a.mcap", topic="/rear").scans == 1
    assert set(summarize(tmp_path / "a.mcap").topics) == {"/scan"}


def _flaser(n: int = 4, ranges: str = "1 2 81.9 3") -> str:
    return f"FLASER {n} {ranges} 0 0 0 0.5 0.25 0.1 12.5 host 12.6\n"


@pytest.mark.parametrize(
    "content,message",
    [
        ("ODOM 0 0 0 0 0 0 1 h 1\n", "no FLASER lines"),
        (_flaser(5), "needs 16 fields, has 15"),
        (_flaser(ranges="1 2 x 3"), "not a number"),
        (_flaser(ranges="1 2 nan 3"), "non-finite"),
        ("FLASER abc\n", "without a beam count"),
        ("\xff\xfe binary\n", "cannot be read as a CARMEN log"),
    ],
)
def test_bad_carmen_logs_are_refused_without_output(tmp_path, content, message) -> None:
    log = tmp_path / "bad.log"
    log.write_bytes(content.encode("latin-1"))
    out = tmp_path / "out.mcap"
    with pytest.raises(ImportFailed, match=message):
        import_carmen(log, out)
    assert list(tmp_path.iterdir()) == [log]  # no output, no temporary file


def test_cut_gzip_log_is_refused(tmp_path: Path) -> None:
    data = gzip.compress((_flaser() * 2000).encode())
    log = tmp_path / "cut.log.gz"
    log.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImportFailed, match="cannot be read"):
        import_carmen(log, tmp_path / "out.mcap")
    assert list(tmp_path.iterdir()) == [log]


def test_plain_carmen_log(tmp_path: Path) -> None:
    log = tmp_path / "ok.log"
    log.write_text("# comment\nPARAM a 1 h 0\n" + _flaser() + "RLASER 1 2 h 3\n")
    report = import_carmen(log, tmp_path / "ok.mcap")
    assert (report.scans, report.skipped) == (1, {"PARAM": 1, "RLASER": 1})
    [(log_ns, scan)] = decoded(tmp_path / "ok.mcap", "/scan")
    assert scan.ranges[2] == np.inf and scan.ranges[3] == 3.0  # 81.9 m: no return
    assert (scan.stamp_ns, log_ns) == (12_500_000_000, 12_600_000_000)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RECORD, *args], capture_output=True, text=True, timeout=60)


def test_cli_imports_and_refuses_in_one_line(real_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "intel.mcap"
    ok = run_cli("import-carmen", str(real_data / "laser" / "intel-corrected.log.gz"), str(out))
    assert ok.returncode == 0, ok.stderr
    assert "910 scans of 180 beams" in ok.stderr
    info = run_cli("info", str(out))
    assert info.returncode == 0 and "finished" in info.stdout
    assert "/scan" in info.stdout and "910 messages" in info.stdout

    not_bag = tmp_path / "x.bag"
    not_bag.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 40)
    string_bag = _bag(tmp_path / "chat.bag", {"/chatter": "std_msgs/msg/String"})
    cases = [
        (("import-bag", str(not_bag), str(tmp_path / "a.mcap")), "not a readable ROS 1 bag"),
        (("import-bag", str(string_bag), str(tmp_path / "b.mcap")), "no sensor_msgs/LaserScan"),
        (("import-bag", str(tmp_path / "none.bag"), str(tmp_path / "c.mcap")), "no such file"),
        (("import-carmen", str(not_bag), str(tmp_path / "d.mcap")), "no FLASER"),
        (("import-carmen", str(not_bag), str(out)), "exists"),
        (("import-carmen", str(not_bag), str(tmp_path / "e.txt")), "must end in .mcap"),
        (("info", str(not_bag)), "not an MCAP"),
    ]
    for args, message in cases:
        result = run_cli(*args)
        assert result.returncode == 2, (args, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("sli-record: "), result.stderr
        assert message in lines[0], (args, lines[0])
    leftovers = {p.name for p in tmp_path.iterdir()}
    assert leftovers == {"intel.mcap", "x.bag", "chat.bag"}
