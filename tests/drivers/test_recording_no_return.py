"""Recordings keep "nothing within range" (+inf) apart from invalid readings (NaN).

JSON has neither: both are written as null, and `no_return` lists the nulls that are +inf.
Old recordings (the fixtures in tests/data/, made before the field) and other writers'
`foxglove.LaserScan` messages have no such list: every null still reads as NaN.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from locations import DATA
from mcap.reader import make_reader

from sli.drivers.base import Scan
from sli.drivers.recording import Recorder, RecordingWriter
from sli.drivers.recording_format import scan_from_json, scan_json
from sli.drivers.recording_reader import RecordingReader
from sli.drivers.replay_robot import ReplayRobot

OLD_FIXTURES = ("emulated_turtlebot.mcap", "emulated_urg04lx.mcap", "olin_urg04lx.mcap")


def _scan(stamp_ns: int, seed: int = 0) -> Scan:
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.05, 29.0, 1081).astype(np.float32)
    draw = rng.random(1081)
    ranges[draw < 0.2] = np.inf  # open space
    ranges[(draw >= 0.2) & (draw < 0.3)] = np.nan  # invalid
    angles = np.linspace(-2.356194, 2.356194, 1081).astype(np.float32)
    return Scan(ranges, angles, stamp_ns, 0.023, 30.0)


def _scan_messages(path: Path) -> list[dict]:
    with RecordingReader(path) as reader:
        return [json.loads(m.data) for m in reader.messages() if m.channel.topic == "/scan"]


def _assert_same_scan(back: Scan, scan: Scan) -> None:
    assert np.array_equal(np.isposinf(back.ranges), np.isposinf(scan.ranges))
    assert np.array_equal(np.isnan(back.ranges), np.isnan(scan.ranges))
    ok = np.isfinite(scan.ranges)
    assert np.allclose(back.ranges[ok], scan.ranges[ok], atol=1e-5)


def test_a_recorded_scan_keeps_no_returns_apart_from_invalid_readings(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    scan = _scan(5_000_000_000)
    with Recorder(path, fsync=False) as rec:
        rec.write_scan(scan)
    (msg,) = _scan_messages(path)
    # what a Foxglove-style viewer reads: numbers and nulls only, a null at both kinds
    assert all(r is None or isinstance(r, float) for r in msg["ranges"])
    assert msg["ranges"].count(None) == int((~np.isfinite(scan.ranges)).sum())
    assert msg["no_return"] == np.flatnonzero(np.isposinf(scan.ranges)).tolist()
    assert all(msg["ranges"][i] is None for i in msg["no_return"])
    _assert_same_scan(scan_from_json(msg), scan)


def test_the_schema_in_the_file_declares_the_field(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    with Recorder(path, fsync=False) as rec:
        rec.write_scan(_scan(1))
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    (laser,) = [s for s in summary.schemas.values() if s.name == "foxglove.LaserScan"]
    field = json.loads(laser.data)["properties"]["no_return"]
    assert field["type"] == "array" and field["items"]["type"] == "integer"


def test_a_scan_with_nothing_to_list_says_so() -> None:
    ranges = np.array([1.0, np.nan, 2.0], np.float32)
    msg = scan_json(Scan(ranges, np.zeros(3, np.float32), 0, 0.02, 5.6))
    assert msg["no_return"] == []  # present and empty: every null is an invalid reading
    assert np.isnan(scan_from_json(msg).ranges[1])


@pytest.mark.parametrize("name", OLD_FIXTURES)
def test_old_recordings_read_as_before(name: str) -> None:
    messages = _scan_messages(DATA / name)
    assert messages
    for msg in messages:
        assert "no_return" not in msg  # made before the field existed
        back = scan_from_json(msg)
        nulls = np.array([r is None for r in msg["ranges"]])
        assert not np.isinf(back.ranges).any()
        assert np.array_equal(np.isnan(back.ranges), nulls)  # every null an invalid reading
        numbers = np.array([r for r in msg["ranges"] if r is not None], np.float32)
        assert np.array_equal(back.ranges[~nulls], numbers)


def test_other_writers_laser_scans_read_as_before() -> None:
    foreign = {  # Foxglove's own fields only: no range limits, no no_return
        "timestamp": {"sec": 1, "nsec": 5},
        "frame_id": "laser",
        "start_angle": -1.0,
        "end_angle": 1.0,
        "ranges": [1.5, None, 3.0],
        "intensities": [],
    }
    back = scan_from_json(foreign)
    assert back.ranges[0] == 1.5 and np.isnan(back.ranges[1]) and back.ranges[2] == 3.0
    assert (back.range_min, back.range_max, back.stamp_ns) == (0.0, np.inf, 1_000_000_005)


@pytest.mark.parametrize("bad", [[3], [0], [-1], [1.0], "1", [True]])
def test_a_no_return_list_that_names_no_null_range_is_refused(bad: object) -> None:
    msg = scan_json(Scan(np.array([1.0, np.inf, 2.0], np.float32), np.zeros(3, np.float32), 0,
                         0.02, 5.6))  # fmt: skip
    msg["no_return"] = bad
    with pytest.raises(ValueError, match="no_return"):
        scan_from_json(msg)


def test_replay_of_decoded_scans_restores_inf(tmp_path: Path) -> None:
    """A recording without raw bytes (a simulator run, an import) replays its /scan JSON."""
    path = tmp_path / "decoded.mcap"
    scans = [_scan(1_000_000_000 + i * 25_000_000, seed=i) for i in range(5)]
    writer = RecordingWriter(path, fsync=False)
    for scan in scans:
        writer.write_scan(scan)
    writer.close()
    robot = ReplayRobot(path)
    robot.start()
    now, seen = 7_000_000_000, []
    while not robot.finished():
        robot.poll(now)
        scan = robot.scan()
        if scan is not None and (not seen or scan is not seen[-1]):
            seen.append(scan)
        now += 1_000_000
    robot.close()
    assert len(seen) == len(scans) and robot.unreadable == 0
    for back, scan in zip(seen, scans, strict=True):
        _assert_same_scan(back, scan)
