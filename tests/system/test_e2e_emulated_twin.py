"""The digital twin itself: the simulator's world seen and driven through both real drivers, and
its command line (`python -m sli.drivers.emulated`)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sli.drivers.emulated import DigitalTwin
from sli.drivers.turtlebot import TurtleBot
from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world

TWIN = (sys.executable, "-m", "sli.drivers.emulated")
EXACT = SimParams(laser_noise=0.0)


def wait_until(predicate, timeout: float = 3.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(0.005)


def drive(bot: TurtleBot, v: float, omega: float, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        bot.set_velocity(v, omega)
        time.sleep(0.015)


def twin_with(tmp_path, obstacles: Obstacles) -> DigitalTwin:
    world = custom_world((0.0, 0.0, 0.0), (10.0, 0.0), obstacles=obstacles, params=EXACT)
    return DigitalTwin(world, kobuki_link=tmp_path / "kobuki", hokuyo_link=tmp_path / "hokuyo")


def test_the_laser_sees_the_world_from_where_the_robot_is(tmp_path):
    # one post on the robot's left, a wall far ahead: left and right must not be swapped
    obstacles = Obstacles(circles=[(0.0, 2.0, 0.25)], walls=[(6.0, -5.0, 6.0, 5.0)])
    with twin_with(tmp_path, obstacles) as twin:
        bot = TurtleBot(*twin.ports)
        bot.start()
        try:
            scan = bot.scan()
            left = int(np.argmin(np.abs(scan.angles - math.pi / 2)))
            right = int(np.argmin(np.abs(scan.angles + math.pi / 2)))
            ahead = int(np.argmin(np.abs(scan.angles)))
            assert scan.ranges[left] == pytest.approx(1.75, abs=0.002)
            assert scan.ranges[right] == np.inf  # nothing within 30 m on the right: free
            assert scan.ranges[ahead] == pytest.approx(6.0, abs=0.002)

            # drive a curve, stop, and compare with the simulator's own laser at the pose
            drive(bot, 0.3, 0.4, 1.5)
            drive(bot, 0.0, 0.0, 0.8)
            wait_until(lambda: twin.world.robot[3] == 0.0 and twin.world.robot[4] == 0.0)
            time.sleep(0.1)
            x, y, yaw = twin.pose()
            assert x > 0.2 and yaw > 0.2  # it did move and turn left
            odom = bot.odometry()
            assert odom.x == pytest.approx(x, abs=0.01) and odom.y == pytest.approx(y, abs=0.01)
            assert odom.yaw == pytest.approx(yaw, abs=0.01)
            expected = twin.world.robot_scan()  # noise-free params: the exact ranges
            got = bot.scan().ranges
            assert np.array_equal(np.isposinf(got), np.isposinf(expected))
            assert not np.isnan(got).any()
            valid = np.isfinite(got)
            assert np.abs(got[valid] - expected[valid]).max() <= 0.0006  # mm on the wire
        finally:
            bot.close()


def test_touching_a_post_sets_the_bumper(tmp_path):
    with twin_with(tmp_path, Obstacles(circles=[(0.9, 0.0, 0.3)])) as twin:
        bot = TurtleBot(*twin.ports)
        bot.start()
        try:
            assert bot.safety().bumper == 0
            end = time.monotonic() + 5.0
            while bot.safety().bumper == 0 and time.monotonic() < end:
                bot.set_velocity(0.3, 0.0)
                time.sleep(0.015)
            assert bot.safety().bumper == 2  # centre bumper
            assert twin.pose()[0] == pytest.approx(0.9 - 0.3 - 0.17, abs=0.05)
        finally:
            bot.close()


def test_command_line_twin_serves_a_robot_and_ends_on_sigterm(tmp_path):
    kobuki, hokuyo = tmp_path / "kobuki", tmp_path / "hokuyo"
    proc = subprocess.Popen(
        [*TWIN, "--kobuki-link", str(kobuki), "--hokuyo-link", str(hokuyo),
         "--scenario", "random", "--seed", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        lines = [proc.stdout.readline().strip() for _ in range(2)]
        assert lines == [f"kobuki: {kobuki}", f"hokuyo: {hokuyo}"]
        bot = TurtleBot(str(kobuki), str(hokuyo))
        bot.start()
        try:
            drive(bot, 0.2, 0.0, 0.5)
            assert bot.odometry().v > 0.05
            assert np.isfinite(bot.scan().ranges).sum() > 100
        finally:
            bot.close()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert not kobuki.exists() and not hokuyo.exists()  # the devices are gone
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize(
    "args,message",
    [
        (["--duration", "0"], "argument --duration: expected a number in (0, "),
        (["--seed", "-1"], "seed"),
        (["--scenario", "replay"], "replay"),
        (["--kobuki-link", "{file}"], "exists and is not a symlink"),
        (["--kobuki-link", "{link}", "--hokuyo-link", "{link}"], "must differ"),
    ],
)
def test_command_line_refusals_are_one_line_and_exit_2(tmp_path, args, message):
    plain = tmp_path / "plain"
    plain.write_text("a regular file\n")
    args = [a.format(file=plain, link=tmp_path / "dev") for a in args]
    result = subprocess.run([*TWIN, *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert plain.read_text() == "a regular file\n"
