"""No-returns end to end: the simulator's +inf beams reach the runtime as +inf, not NaN.

The digital twin's UTM-30LX emulator sends the simulated robot's +inf beams as code 1 ("no
object in the range"), the real driver reads it as +inf, `sli-runtime --robot kobuki
--record` writes the loop's scans as ROS 2 LaserScans with +inf kept, and replaying that recording
(its raw bytes through the codec) gives the same +inf beams again.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from sli.drivers.emulated import DigitalTwin
from sli.drivers.hokuyo.device import HokuyoDevice
from sli.drivers.recording_reader import RecordingReader
from sli.drivers.recording_ros2 import scan_from_message
from sli.drivers.replay_robot import ReplayRobot
from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")
# A wall on the left and one ahead, a post on the right, open space behind and to the right.
ROOM = Obstacles(circles=[(1.0, -1.5, 0.3)], walls=[(-3.0, 2.0, 8.0, 2.0), (6.0, -4.0, 6.0, 2.0)])
MM = 0.0006  # the wire carries whole millimetres


def _twin(tmp_path: Path) -> DigitalTwin:
    world = custom_world((0.0, 0.0, 0.0), (4.0, 0.0), obstacles=ROOM,
                         params=SimParams(laser_noise=0.0))  # fmt: skip
    return DigitalTwin(world, kobuki_link=tmp_path / "kobuki", hokuyo_link=tmp_path / "hokuyo")


def _assert_as_simulated(ranges: np.ndarray, expected: np.ndarray) -> None:
    assert np.array_equal(np.isposinf(ranges), np.isposinf(expected))
    assert not np.isnan(ranges).any()  # the simulated robot reports no invalid beams
    hit = np.isfinite(expected)
    assert np.abs(ranges[hit] - expected[hit]).max() <= MM


def test_the_driver_reads_the_simulators_no_returns_as_inf(tmp_path: Path) -> None:
    with _twin(tmp_path) as twin:
        expected = twin.world.robot_scan()  # the robot stands still: its scan at any time
        assert 200 < np.isposinf(expected).sum() < 900  # both kinds of beam occur
        device = HokuyoDevice(twin.hokuyo.port)
        device.start()
        try:
            assert device.wait_streaming(5.0)
            first = device.latest_scan()
            assert first is not None
            scan = device.wait_scan(1.0, newer_than_ns=first.stamp_ns)
            assert scan is not None
            _assert_as_simulated(scan.ranges, expected)
            sent = twin.hokuyo.scans[-1].values  # on the wire: code 1, "no object"
            assert set(sent[np.isposinf(expected)].tolist()) == {1}
        finally:
            device.close()


def test_the_runtime_records_and_replays_inf_where_the_simulator_had_it(tmp_path: Path) -> None:
    recording = tmp_path / "run.mcap"
    with _twin(tmp_path) as twin:
        expected = twin.world.robot_scan()
        kobuki_port, hokuyo_port = twin.ports
        # no goal: the robot stays where it is, so every scan sees the same beams
        result = subprocess.run(
            [*RUNTIME, "--robot", "kobuki", "--kobuki-port", kobuki_port,
             "--hokuyo-port", hokuyo_port, "--pedestrians", "none", "--no-telemetry",
             "--quiet", "--duration", "2", "--record", str(recording)],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        assert np.allclose(twin.pose(), 0.0, atol=1e-6)  # it did not move

    # what the loop handed its observation builder, as the recorder wrote it (ROS 2 CDR,
    # read back with rosbags' own Jazzy store)
    store = get_typestore(Stores.ROS2_JAZZY)
    with RecordingReader(recording) as reader:
        messages = [
            store.deserialize_cdr(m.data, "sensor_msgs/msg/LaserScan")
            for m in reader.messages()
            if m.channel.topic == "/scan"
        ]
    assert len(messages) > 20
    for msg in messages:
        assert np.flatnonzero(np.isposinf(msg.ranges)).tolist() == (
            np.flatnonzero(np.isposinf(expected)).tolist()
        )
        _assert_as_simulated(scan_from_message(msg).ranges, expected)

    # replay: the recorded SCIP bytes through the codec again
    robot = ReplayRobot(recording)
    robot.start()
    now, replayed = time.monotonic_ns(), 0
    while not robot.finished():
        robot.poll(now)
        scan = robot.scan()
        if scan is not None:
            _assert_as_simulated(scan.ranges, expected)
            replayed += 1
        now += 5_000_000
    robot.close()
    assert replayed > 20
