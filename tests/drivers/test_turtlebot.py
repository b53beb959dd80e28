"""TurtleBot (Kobuki + Hokuyo) over real pseudo-terminals against the two device emulators."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import serial
from e2e_emulated import settled_base_control

from sli.drivers.base import RobotError
from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.kobuki import FirmwareRefused
from sli.drivers.kobuki.codec import BaseControl, SoundSequence
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.turtlebot import TurtleBot


def wait_until(predicate, timeout: float = 3.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(0.005)


@pytest.fixture
def devices(tmp_path):
    base = KobukiEmulator(tmp_path / "kobuki").start()
    laser = HokuyoEmulator("UTM-30LX", link=tmp_path / "hokuyo").start()
    yield base, laser
    base.close()
    laser.close()


def test_start_streams_scans_and_odometry_and_reports_both_devices(devices):
    base, laser = devices
    taps: list[tuple[str, str, int, bytes]] = []
    lock = threading.Lock()

    def tap(device: str, direction: str, stamp_ns: int, data: bytes) -> None:
        with lock:
            taps.append((device, direction, stamp_ns, data))

    bot = TurtleBot(base.port, laser.port, raw_tap=tap)
    bot.start()
    try:
        bot.poll(time.monotonic_ns())  # a no-op for a threaded robot
        assert bot.tracks() is None  # pedestrians come from an external tracker
        scan = bot.scan()
        assert scan is not None and scan.ranges.shape == (1081,) == scan.angles.shape
        assert scan.angles[0] == pytest.approx(-0.75 * math.pi, abs=1e-5)
        assert scan.angles[540] == pytest.approx(0.0, abs=1e-6)
        assert np.isnan(scan.ranges).any() and np.isfinite(scan.ranges).any()
        assert scan.range_min == pytest.approx(0.023) and scan.range_max == pytest.approx(60.0)
        assert 0 <= time.monotonic_ns() - scan.stamp_ns < 200_000_000
        # the room's wall 2 m to the left is seen at 2 m (mm quantisation)
        left = int(np.argmin(np.abs(scan.angles - math.pi / 2)))
        assert scan.ranges[left] == pytest.approx(2.0, abs=0.002)

        wait_until(lambda: bot.odometry() is not None)
        assert bot.safety().battery_v == pytest.approx(15.7, abs=0.05)
        names = [(d.name, d.connected) for d in bot.devices()]
        assert names == [("kobuki", True), ("hokuyo", True)]
        assert "firmware 1.2.0" in bot.devices()[0].detail
        assert "streaming" in bot.devices()[1].detail

        # the base drives: 1 s at 0.2 m/s straight ahead
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            bot.set_velocity(0.2, 0.0)
            time.sleep(0.015)
        assert base.base_control == BaseControl(200, 0)
        odom = bot.odometry()
        assert odom.x == pytest.approx(0.2, abs=0.03) and abs(odom.y) < 0.01
        assert odom.v == pytest.approx(0.2, abs=0.02)
        newer = bot.scan()
        assert newer.stamp_ns > scan.stamp_ns  # the laser keeps streaming

        bot.beep()
        wait_until(lambda: base.commands(SoundSequence))
    finally:
        bot.close()
    assert settled_base_control(base) == BaseControl(0, 0)
    bot.close()  # a second close is harmless
    with lock:
        seen = {(device, direction) for device, direction, _, _ in taps}
    assert seen == {("kobuki", "rx"), ("kobuki", "tx"), ("hokuyo", "rx"), ("hokuyo", "tx")}
    assert b"MD0000108001000" in b"".join(d for dev, way, _, d in taps if dev == "hokuyo")


def test_close_while_driving_sends_zero_and_releases_both_ports(devices):
    base, laser = devices
    bot = TurtleBot(base.port, laser.port)
    bot.start()
    bot.set_velocity(0.3, 0.5)
    wait_until(lambda: base.base_control != BaseControl(0, 0))
    bot.close()
    assert settled_base_control(base) == BaseControl(0, 0) == base.base_control
    wait_until(lambda: laser.commands[-1] == b"QT")  # the laser was told to stop measuring
    # both ports are free again: another robot can open them at once
    again = TurtleBot(base.port, laser.port)
    again.start()
    again.close()


def test_missing_kobuki_port_is_one_line_and_releases_the_laser(devices, tmp_path):
    _, laser = devices
    bot = TurtleBot(str(tmp_path / "nothing"), laser.port)
    with pytest.raises(RobotError, match="cannot open Kobuki port") as info:
        bot.start()
    assert "\n" not in str(info.value)
    bot.close()  # after a failed start: nothing left to release, no error
    wait_until(lambda: not _laser_busy(laser.port))


def test_kobuki_firmware_major_2_is_refused(tmp_path, devices):
    _, laser = devices
    with KobukiEmulator(tmp_path / "kobuki2", firmware=(2, 0, 1)) as base:
        bot = TurtleBot(base.port, laser.port)
        with pytest.raises(FirmwareRefused, match=r"firmware 2\.0\.1.*major version 1") as info:
            bot.start()
        assert isinstance(info.value, RobotError) and "\n" not in str(info.value)


def test_laser_that_does_not_stream_fails_start_within_its_timeout(tmp_path, devices):
    base, _ = devices
    bot = TurtleBot(base.port, str(tmp_path / "no-laser"), laser_timeout_s=0.6)
    t0 = time.monotonic()
    with pytest.raises(RobotError, match=r"Hokuyo on .*no-laser: no scan within 0\.6 s") as info:
        bot.start()
    assert time.monotonic() - t0 < 3.0
    message = str(info.value)
    assert "cannot open" in message and "\n" not in message
    assert settled_base_control(base) == BaseControl(0, 0)  # the base was let go stopped


def test_a_silent_laser_fails_start_too(tmp_path, devices):
    base, _ = devices
    with HokuyoEmulator("UTM-30LX", link=tmp_path / "mute") as mute:
        mute.stall(10.0)
        bot = TurtleBot(base.port, mute.port, laser_timeout_s=0.8)
        with pytest.raises(RobotError, match=r"no scan within 0\.8 s"):
            bot.start()


def test_bad_laser_timeout_is_refused():
    with pytest.raises(ValueError, match="laser_timeout_s"):
        TurtleBot(laser_timeout_s=0)


def _laser_busy(port: str) -> bool:
    """Is the port held by a driver (they open ports exclusively, with flock)?"""
    try:
        serial.Serial(port, 115200, exclusive=True).close()
    except serial.SerialException:
        return True
    return False
