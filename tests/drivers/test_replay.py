"""The replay robot: recorded bytes through the drivers' codecs give what the drivers published."""

from __future__ import annotations

import json
import time
from dataclasses import astuple, dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from locations import DATA

from sli.drivers import recording_ros2
from sli.drivers.base import Odometry, RobotError, Scan
from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.record_cli import POLL_S, DeviceSession
from sli.drivers.recording import Recorder
from sli.drivers.recording_format import odometry_from_json, scan_from_json
from sli.drivers.recording_reader import RecordingReader
from sli.drivers.replay_robot import ReplayRobot

TURTLEBOT = DATA / "emulated_turtlebot.mcap"
URG = DATA / "emulated_urg04lx.mcap"
OLIN = DATA / "olin_urg04lx.mcap"
STAMP_TOLERANCE_NS = 1_000_000  # replayed TM1 round trips use the taps' stamps (µs later)
RECORD_DEADLINE_S = 60.0  # a live recording that has not got its readings by then is stuck


def _yaw(odometry: Odometry | None) -> float:
    return 0.0 if odometry is None else odometry.yaw


def _x(odometry: Odometry | None) -> float:
    return 0.0 if odometry is None else odometry.x


@dataclass
class Replayed:
    """Every distinct reading a replay handed over, stamps back on the recording's clock."""

    scans: list[Scan] = field(default_factory=list)
    odometry: list[Odometry] = field(default_factory=list)
    ticks: int = 0


def replay_all(path: Path, step_ns: int = 1_000_000) -> tuple[ReplayRobot, Replayed]:
    robot = ReplayRobot(path)
    robot.start()
    out = Replayed()
    now = 10_000_000_000
    while not robot.finished():
        robot.poll(now)
        scan, odom = robot.scan(), robot.odometry()
        if scan is not None and (not out.scans or scan is not out.scans[-1]):
            out.scans.append(scan)
        if odom is not None and (not out.odometry or odom is not out.odometry[-1]):
            out.odometry.append(odom)
        now += step_ns
        out.ticks += 1
    shift = robot.start_ns - 10_000_000_000
    out.scans = [replace(s, stamp_ns=s.stamp_ns + shift) for s in out.scans]
    out.odometry = [replace(o, stamp_ns=o.stamp_ns + shift) for o in out.odometry]
    return robot, out


def recorded_readings(path: Path) -> tuple[list[Scan], list[Odometry], bool]:
    """What the live drivers published, as the recorder wrote it (decoded messages, format 1
    JSON or format 2 CDR), and whether the scans keep no-returns apart from invalid readings
    (format 2, or format 1's `no_return` field)."""
    scans, odometry, lossless = [], [], True
    with RecordingReader(path) as reader:
        for m in reader.messages():
            topic, cdr = m.channel.topic, m.channel.encoding == "cdr"
            if topic == "/scan" and cdr:
                scans.append(
                    recording_ros2.scan_from_message(
                        recording_ros2.decode(m.data, m.channel.schema)
                    )
                )
            elif topic == "/scan":
                msg = json.loads(m.data)
                lossless = lossless and "no_return" in msg
                scans.append(scan_from_json(msg))
            elif topic == "/odom" and cdr:
                msg = recording_ros2.decode(m.data, m.channel.schema)
                odometry.append(recording_ros2.odometry_from_message(msg))
            elif topic == "/odom":
                odometry.append(odometry_from_json(json.loads(m.data)))
    return scans, odometry, lossless


def assert_replay_matches_recording(
    path: Path, exact_odometry: bool = True, odometry_stamp_tolerance_ns: int = 0
) -> Replayed:
    live_scans, live_odom, lossless = recorded_readings(path)
    robot, replayed = replay_all(path)
    robot.close()
    assert live_scans and replayed.scans
    stamps = np.array([s.stamp_ns for s in replayed.scans])
    for live in live_scans:  # every scan the driver published comes back, same data
        i = int(np.argmin(np.abs(stamps - live.stamp_ns)))
        assert abs(int(stamps[i]) - live.stamp_ns) <= STAMP_TOLERANCE_NS
        again = replayed.scans[i]
        if lossless:
            assert np.array_equal(np.isnan(again.ranges), np.isnan(live.ranges))
            assert np.array_equal(np.isposinf(again.ranges), np.isposinf(live.ranges))
        else:  # written before `no_return`: the recorded nulls are the replay's NaN and +inf
            assert np.array_equal(~np.isfinite(again.ranges), np.isnan(live.ranges))
        ok = np.isfinite(live.ranges)
        assert np.allclose(again.ranges[ok], live.ranges[ok], atol=1e-5)
        assert np.allclose(again.angles, live.angles, atol=1e-6)
        # (format 2's LaserScan holds them as float32)
        limits = (live.range_min, live.range_max)
        assert (again.range_min, again.range_max) == pytest.approx(limits, rel=1e-7)
    # (the replay may hold more: a recorder polling the drivers can miss a reading, the raw
    # bytes have them all)
    odom_stamps = np.array([o.stamp_ns for o in replayed.odometry])
    for live in live_odom:  # same frames, same integer arithmetic: bit-identical odometry
        i = int(np.argmin(np.abs(odom_stamps - live.stamp_ns)))
        assert abs(int(odom_stamps[i]) - live.stamp_ns) <= odometry_stamp_tolerance_ns
        again = replace(replayed.odometry[i], stamp_ns=live.stamp_ns)
        if exact_odometry:
            assert again == live
        else:  # format 2 writes the yaw as a quaternion: back within a few ulps
            assert astuple(again)[:5] == pytest.approx(astuple(live)[:5], rel=1e-12, abs=1e-12)
    return replayed


def test_fixture_of_both_emulators_replays_what_the_drivers_published() -> None:
    # Recorded by drivers that stamped a frame when it was read; they stamp it at the base's
    # time now (drivers/kobuki/clock.py): the same frames, within the link's jitter.
    replayed = assert_replay_matches_recording(TURTLEBOT, odometry_stamp_tolerance_ns=10_000_000)
    assert len(replayed.scans) >= 100  # 3 s at 40 Hz
    assert replayed.scans[0].ranges.shape == (1081,)
    # its raw bytes carry the UTM-30LX's "no object" code: the codec reads it as +inf now
    assert all(np.isposinf(s.ranges).sum() > 100 for s in replayed.scans)
    last = replayed.odometry[-1]
    assert last.v == pytest.approx(0.2, abs=0.02) and last.omega == pytest.approx(0.4, abs=0.05)
    assert np.hypot(last.x, last.y) > 0.3  # it drove an arc


def test_urg04lx_geometry_comes_from_its_recorded_pp_reply() -> None:
    replayed = assert_replay_matches_recording(URG)
    scan = replayed.scans[0]
    assert scan.ranges.shape == (682,)  # AMIN 44 .. AMAX 725
    assert scan.angles[0] == pytest.approx((44 - 384) * 2 * np.pi / 1024, abs=1e-6)
    assert (scan.range_min, scan.range_max) == (0.02, 5.6)
    assert replayed.odometry == []


@pytest.mark.parametrize("profile", ["", "ros2"])
def test_live_round_trip_over_ptys(tmp_path: Path, profile: str) -> None:
    """Record the real drivers against both emulators, then replay: the same readings, in
    format 1 and in format 2 (the ROS 2 profile)."""
    path = tmp_path / "live.mcap"
    with KobukiEmulator() as kobuki, HokuyoEmulator("UTM-30LX") as hokuyo:
        recorder = Recorder(path, profile=profile)
        session = DeviceSession(recorder, kobuki.port, hokuyo.port)
        session.start(5.0)
        assert session.kobuki is not None
        deadline = time.monotonic() + RECORD_DEADLINE_S
        while session.scans_recorded < 40 or _yaw(session.kobuki.odometry()) > -0.2:
            assert time.monotonic() < deadline, "the devices stopped delivering"
            session.kobuki.set_velocity(0.3, -0.5)
            session.record_readings()
            time.sleep(POLL_S)
        session.close()
        recorder.close()
    replayed = assert_replay_matches_recording(path, exact_odometry=not profile)
    assert len(replayed.scans) >= 40
    assert replayed.odometry[-1].yaw < -0.1  # turned clockwise
    last = replayed.scans[-1]  # the room's doorway and glass pane, kept apart
    assert np.isposinf(last.ranges).any() and np.isnan(last.ranges).any()


def test_turtlebot_recorded_as_the_runtime_does_replays_the_same(tmp_path: Path) -> None:
    """The runtime's way: one `device_tap` for the TurtleBot, readings written each tick."""
    from sli.drivers.recording import ReadingsRecorder
    from sli.drivers.turtlebot import TurtleBot

    path = tmp_path / "runtime.mcap"
    with KobukiEmulator() as kobuki, HokuyoEmulator("UTM-30LX") as hokuyo:
        recorder = Recorder(path, metadata={"source": "test"})
        readings = ReadingsRecorder(recorder)
        bot = TurtleBot(kobuki.port, hokuyo.port, raw_tap=recorder.device_tap)
        bot.start()
        deadline = time.monotonic() + RECORD_DEADLINE_S
        while readings.scans < 25 or _x(bot.odometry()) < 0.1:
            assert time.monotonic() < deadline, "the robot stopped delivering"
            now = time.monotonic_ns()
            bot.poll(now)
            bot.set_velocity(0.2, 0.0)
            readings.update(
                now, scan=bot.scan(), odometry=bot.odometry(), safety=bot.safety(),
                devices=bot.devices(),
            )  # fmt: skip
            time.sleep(1 / 60)
        bot.close()
        recorder.close()
    replayed = assert_replay_matches_recording(path)
    assert len(replayed.scans) >= 25 and replayed.odometry[-1].x > 0.05


def test_real_clock_replays_at_recorded_timing() -> None:
    """On the real clock the replay hands over each scan once its recorded time has come,
    stamped on this machine's clock, and its position never runs ahead of the real one."""
    robot = ReplayRobot(TURTLEBOT)
    robot.start()
    start = time.monotonic_ns()
    seen: list[Scan] = []
    ages = []
    deadline = time.monotonic() + RECORD_DEADLINE_S
    while len(seen) < 25:
        assert time.monotonic() < deadline, "the replay stopped handing over scans"
        now = time.monotonic_ns()
        robot.poll(now)
        scan = robot.scan()
        if scan is not None and (not seen or scan is not seen[-1]):
            seen.append(scan)
            ages.append(now - scan.stamp_ns)
        time.sleep(0.005)
    wall_s = (time.monotonic_ns() - start) * 1e-9
    position_s = robot.position_s()
    robot.close()
    assert 0 < position_s <= wall_s
    assert not robot.finished()
    assert [s.stamp_ns for s in seen] == sorted(s.stamp_ns for s in seen)
    # rebased onto our clock when handed over: never ahead of it, and not the recording's own
    assert all(0 <= age < 10_000_000_000 for age in ages)


def test_virtual_clock_runs_as_fast_as_the_loop_ticks() -> None:
    robot = ReplayRobot(TURTLEBOT)
    robot.start()
    period = 1_000_000_000 // 60
    t, ticks = 0, 0
    wall = time.perf_counter()
    while not robot.finished():
        robot.poll(t)
        robot.scan()
        robot.odometry()
        robot.set_velocity(0.1, 0.0)
        t += period
        ticks += 1
    wall = time.perf_counter() - wall
    assert ticks == pytest.approx(3.05 * 60, abs=10)  # the recording's length in loop ticks
    assert wall < 2.0  # much faster than the 3 s it lasted
    assert len(robot.commands) == ticks and robot.commands[-1][1:] == (0.1, 0.0)
    assert robot.tracks() is None
    names = [d.name for d in robot.devices()]
    assert names == ["kobuki", "hokuyo", "replay"]
    assert robot.errors()["kobuki"]["bad_checksum"] == 0
    robot.close()
    robot.close()


def test_a_truncated_recording_replays_up_to_the_cut(tmp_path: Path) -> None:
    data = TURTLEBOT.read_bytes()
    _, whole = replay_all(TURTLEBOT)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    robot, part = replay_all(cut)
    assert robot.finished() and robot.truncated
    assert "cut short" in robot.devices()[-1].detail
    assert 10 <= len(part.scans) < len(whole.scans)
    for a, b in zip(part.scans, whole.scans, strict=False):
        assert a.stamp_ns == b.stamp_ns
        assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
    assert part.odometry == whole.odometry[: len(part.odometry)]


def test_imported_log_replays_its_decoded_scans() -> None:
    robot, replayed = replay_all(OLIN, step_ns=10_000_000)
    assert len(replayed.scans) == 178
    first = replayed.scans[0]
    assert first.ranges.shape == (512,) and first.range_max == pytest.approx(5.6)
    assert np.nanmax(first.ranges) <= 5.6 and np.nanmin(first.ranges) >= 0.02
    assert replayed.odometry == [] and robot.safety().battery_v is None
    stamps = [s.stamp_ns for s in replayed.scans]
    assert np.median(np.diff(stamps)) == pytest.approx(0.1e9, rel=0.05)  # 10 Hz as recorded


def test_bad_and_empty_recordings_are_refused(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_text("hello")
    with pytest.raises(RobotError, match="not an MCAP"):
        ReplayRobot(junk)
    empty = tmp_path / "empty.mcap"
    Recorder(empty, fsync=False).close()
    robot = ReplayRobot(empty)
    with pytest.raises(RobotError, match="no messages"):
        robot.start()
    robot.close()


def test_the_runtime_loop_drives_on_a_replay() -> None:
    """The real loop (bundled ONNX policy, supervisor, arbiter) on the replay, virtual time."""
    from sli.runtime.arbiter import BeepArbiter
    from sli.runtime.interaction import parse_interaction
    from sli.runtime.loop import Loop, LoopConfig
    from sli.runtime.policy import DEFAULT_MODEL, Policy
    from sli.runtime.safety import SafetyConfig, SafetySupervisor
    from sli.runtime.timing import VirtualClock

    robot = ReplayRobot(TURTLEBOT)
    robot.start()
    loop = Loop(
        robot,
        Policy.load(DEFAULT_MODEL),
        SafetySupervisor(SafetyConfig(tracks_required=False)),
        BeepArbiter(0.5, 0.1, 1.0, parse_interaction("none")),
        VirtualClock(),
        LoopConfig(rate_hz=60.0, duration_s=3.0, pedestrians="none"),
    )
    report = loop.run()
    robot.close()
    assert report.ticks == 180
    assert len(robot.commands) >= 150
    assert robot.position_s() == pytest.approx(3.0, abs=0.02)
