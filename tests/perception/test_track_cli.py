"""`sli-track` on each kind of file it reads, with odometry and without, and on bad files: one
line on stderr and exit status 2, never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from locations import DATA
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

TRACK = (sys.executable, "-m", "sli.perception.track_cli")


def track(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([*TRACK, *map(str, args)], capture_output=True, text=True, timeout=120)


def refused(out: subprocess.CompletedProcess) -> str:
    """The one stderr line of a refusal."""
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    return out.stderr


def test_a_carmen_log_gives_people_in_its_odometry_frame(real_data):
    out = track(real_data / "laser" / "intel-corrected.log.gz", "--summary")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["scans"] == summary["scans_with_odometry"] > 800
    assert summary["clusters"] > summary["scans"] and summary["capped_scans"] == 0


def test_one_of_our_recordings_gives_one_line_per_scan_with_odometry():
    recording = DATA / "emulated_turtlebot.mcap"
    lines = track(recording).stdout.splitlines()
    summary = json.loads(track(recording, "--summary").stdout)
    assert len(lines) == summary["scans"] > 50
    assert summary["scans_with_odometry"] >= summary["scans"] - 1  # /odom may come second
    stamps = [json.loads(line)["t"] for line in lines]
    assert stamps == sorted(stamps)
    # the laser sees the circular crowd: legs and people
    assert summary["legs"] > summary["scans"] and summary["people_ids"] >= 1


def test_a_damaged_scan_message_is_one_line(tmp_path):
    bag = tmp_path / "damaged.bag"
    with Writer(bag) as writer:
        store = get_typestore(Stores.ROS1_NOETIC)
        scan = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        writer.write(scan, 1_000_000_000, b"\x01\x00\x00\x00 not a laser scan")
    assert "damaged message" in refused(track(bag))


@pytest.mark.parametrize(
    "text,names",
    [("", "it has no records"), ("ODOM 1 2 3 0 0 0 1.0 host 1.0\nPARAM a b\n", "ODOM, PARAM")],
    ids=["empty", "odometry-only"],
)
def test_a_log_without_laser_scans_names_what_it_has(tmp_path, text, names):
    log = tmp_path / "robot.log"
    log.write_text(text)
    message = refused(track(log))
    assert "no laser scans" in message and names in message


def test_garbage_and_a_bad_classifier_are_refused(tmp_path, real_data):
    for name, head in (("text.log", b"FLASER"), ("noise.bin", b"\xff")):
        garbage = tmp_path / name
        garbage.write_bytes(head + bytes(range(256)) * 8)  # read as a CARMEN log, as a bag
        assert name in refused(track(garbage))
    truncated = tmp_path / "cut.bag"
    truncated.write_bytes((real_data / "laser" / "olin-urg04lx-lidar.bag").read_bytes()[:5000])
    assert "cut.bag" in refused(track(truncated))
    bad = tmp_path / "legs.onnx"
    bad.write_text("no model")
    assert "not a leg classifier" in refused(
        track(DATA / "emulated_turtlebot.mcap", "--classifier", bad)
    )


def test_usage_errors_are_one_line():
    assert "required: file" in refused(track())
    assert "--bogus" in refused(track(DATA / "emulated_turtlebot.mcap", "--bogus"))
