"""The simulated robot obeys the `sli.drivers.base.Robot` interface."""

import math

import numpy as np
import pytest

from sli.drivers.base import Odometry, Robot, SafetyInputs, Scan, Tracks
from sli.drivers.sim_robot import SimRobot
from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world

T0 = 5_000_000_000
TICK = 16_666_667  # 60 Hz


def _run(robot, ticks, start=T0, v=None, omega=0.0):
    now = start
    for _ in range(ticks):
        now += TICK
        robot.poll(now)
        if v is not None:
            robot.set_velocity(v, omega)
    return now


def test_is_a_robot_and_reads_nothing_before_the_first_poll():
    robot = SimRobot()
    assert isinstance(robot, Robot)
    robot.start()
    assert robot.scan() is None and robot.odometry() is None and robot.tracks() is None
    assert robot.safety().battery_v == 16.0
    robot.poll(T0)
    assert isinstance(robot.scan(), Scan) and isinstance(robot.odometry(), Odometry)
    assert isinstance(robot.tracks(), Tracks) and isinstance(robot.safety(), SafetyInputs)
    assert robot.world.t == 0  # the first poll only sets the time origin


def test_poll_advances_by_real_elapsed_time_in_fine_steps():
    robot = SimRobot(seed=2)
    robot.poll(T0)
    now = _run(robot, 60)
    assert robot.world.t == (now - T0) // 10_000_000  # 1 s: 100 fine steps, remainder kept
    robot.poll(now)  # no time passed: nothing happens
    assert robot.world.t == 100
    robot.poll(now + 4_000_000)
    robot.poll(now + 8_000_000)
    assert robot.world.t == 100
    robot.poll(now + 12_000_000)
    assert robot.world.t == 101


def test_scan_is_a_utm30lx_refreshed_at_the_laser_rate():
    robot = SimRobot(seed=1)
    robot.poll(T0)
    first = robot.scan()
    assert first.ranges.shape == (1081,) and first.ranges.dtype == np.float32
    assert first.angles.shape == (1081,)
    assert first.range_min == pytest.approx(0.023) and first.range_max == 30.0
    assert not np.isnan(first.ranges).any()  # the simulator has no invalid readings
    valid = first.ranges[np.isfinite(first.ranges)]  # +inf: no return within range
    assert len(valid) > 0 and np.all((valid >= 0.023) & (valid <= 30.0))
    # the world's no-returns (NaN in its raw scan) come out as +inf, as training observes them
    raw = robot.world.scan()  # a fresh draw of the range noise, same beams without a return
    assert np.isinf(first.ranges).any()
    assert np.array_equal(np.isinf(first.ranges), np.isnan(raw))
    robot.poll(T0 + 10_000_000)
    assert robot.scan() is first  # 10 ms later: same scan
    robot.poll(T0 + 30_000_000)
    second = robot.scan()
    assert second is not first and second.stamp_ns == T0 + 30_000_000
    assert second.stamp_ns <= T0 + 30_000_000


def test_velocity_goes_through_the_acceleration_limits():
    robot = SimRobot(seed=3)
    robot.poll(T0)
    x0 = robot.odometry()
    now = _run(robot, 30, v=0.6, omega=0.0)  # 0.5 s
    odom = robot.odometry()
    assert odom.v == pytest.approx(0.25, abs=0.01)  # 0.5 m/s² for 0.5 s
    assert odom.stamp_ns <= now and odom.stamp_ns > now - 10_000_000
    moved = math.hypot(odom.x - x0.x, odom.y - x0.y)
    assert moved == pytest.approx(0.5 * 0.5 * 0.5**2, abs=0.01)
    robot.set_velocity(5.0, 5.0)  # clamped to the Kobuki's bounds
    _run(robot, 120, start=now)
    odom = robot.odometry()
    assert odom.v == pytest.approx(0.6) and odom.omega == pytest.approx(0.9)


def test_tracks_in_the_odometry_frame_or_none():
    robot = SimRobot(seed=4)
    robot.poll(T0)
    _run(robot, 10)
    tracks = robot.tracks()
    assert tracks.positions.shape == (8, 2) and tracks.positions.dtype == np.float32
    assert np.allclose(tracks.positions, robot.world.ped_pos, atol=1e-5)
    assert tracks.ids.dtype == np.int64 and tracks.stamp_ns <= T0 + 10 * TICK
    blind = SimRobot(seed=4, pedestrians=False)
    blind.poll(T0)
    assert blind.tracks() is None


def test_bumper_bits_on_contact():
    robot = SimRobot()
    box = Obstacles(boxes=[[1.0, 0.0, 0.2, 1.0, 0.0]])
    robot.world = custom_world((0.0, 0.0, 0.0), (4.0, 0.0), obstacles=box)
    robot.poll(T0)
    now = _run(robot, 120, v=0.4)
    assert robot.safety().bumper == 2
    assert robot.episode_outcome() == "obs_collision"
    assert robot.safety().stamp_ns <= now


def test_beep_lasts_its_duration_and_pushes_pedestrians():
    robot = SimRobot(beep_duration=0.5)
    robot.world = custom_world((0.0, 0.0, 0.0), (4.0, 0.0), ped_pos=[(0.6, 0.0)])
    robot.poll(T0)
    robot.beep()
    assert robot.world.beeping and robot.beeps == 1
    now = _run(robot, 24)  # 0.4 s
    assert robot.world.beeping
    _run(robot, 12, start=now)  # 0.6 s
    assert not robot.world.beeping
    assert robot.world.ped_pos[0, 0] > 0.9  # stepped away from the beeping robot


def test_episodes_goal_outcome_and_reset():
    robot = SimRobot(scenario="circular", seed=0)
    goal = robot.episode_goal()
    assert len(goal) == 3 and np.allclose(goal[:2], robot.world.goal[:2])
    assert robot.episode_outcome() is None
    robot.poll(T0)
    now = _run(robot, 30)
    stamp_before = robot.odometry().stamp_ns
    robot.reset(1)
    assert robot.world.seed == 1 and robot.world.t == 0
    assert robot.episode_goal() != goal and robot.episode_outcome() is None
    assert robot.odometry().stamp_ns >= stamp_before  # the time base continues
    now = _run(robot, 60, start=now)
    assert robot.odometry().stamp_ns > stamp_before
    robot.close()
    robot.close()
    assert tuple(robot.world.command) == (0.0, 0.0)


def test_runs_out_of_time_to_timeout():
    # pedestrians that see the robot: nobody walks into it while it stands still
    robot = SimRobot(seed=5, params=SimParams(ped_sees_robot=True))
    robot.poll(T0)
    robot.poll(T0 + 20_000_000_000)  # 20 s of standing still
    assert robot.episode_outcome() == "timeout"
    assert "seed 5" in robot.devices()[0].detail


def test_bad_construction():
    with pytest.raises(ValueError, match="unknown scenario"):
        SimRobot(scenario="maze")
    with pytest.raises(ValueError, match="beep_duration"):
        SimRobot(beep_duration=0.0)
