"""The Kobuki driver over real pseudo-terminals against the device emulator."""

import math
import os
import subprocess
import sys
import time

import pytest

from sli.drivers.kobuki.codec import (
    BaseControl,
    ControllerInfo,
    GetControllerGain,
    Sequence,
    SetControllerGain,
    SoundSequence,
)
from sli.drivers.kobuki.commands import base_control
from sli.drivers.kobuki.driver import FirmwareRefused, KobukiDriver, KobukiError
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.kobuki.parser import command_parser, feedback_parser


def wait_until(predicate, timeout=2.0, step=0.001) -> float:
    """Seconds until `predicate()` holds; fails the test after `timeout`."""
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            pytest.fail(f"condition not met within {timeout} s")
        time.sleep(step)
    return time.monotonic() - start


@pytest.fixture
def emulator(tmp_path):
    emu = KobukiEmulator(tmp_path / "kobuki").start()
    yield emu
    emu.close()


@pytest.fixture
def driver(emulator):
    drv = KobukiDriver(emulator.port)
    drv.start()
    yield drv
    drv.close()


def drive(drv, v, omega, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        drv.set_velocity(v, omega)
        time.sleep(0.015)


def test_handshake_reports_the_device(emulator):
    with KobukiDriver(emulator.port) as drv:
        info = drv.info()
        assert str(info.firmware) == "1.2.0" and str(info.hardware) == "1.0.4"
        assert info.unique_id == emulator.unique_id
        link = drv.link()
        assert link.connected and link.connects == 1 and "firmware 1.2.0" in link.detail
        assert drv.device_status().connected and drv.device_status().name == "kobuki"
        wait_until(lambda: drv.odometry() is not None)
        wait_until(lambda: drv.link().frames >= 30)
        assert drv.link().frames_per_s == pytest.approx(50, abs=10)  # the 20 ms stream
        assert drv.link().feedback_age_s < 0.1


def test_old_two_byte_hardware_version_is_understood(tmp_path):
    emu = KobukiEmulator(tmp_path / "k", legacy_hardware_version=True)
    with emu, KobukiDriver(emu.port) as drv:
        assert str(drv.info().hardware) == "1.0.4" and drv.info().hardware.legacy == 104


def test_firmware_major_other_than_one_is_refused(tmp_path):
    with KobukiEmulator(tmp_path / "k", firmware=(2, 0, 1)) as emu:
        drv = KobukiDriver(emu.port)
        with pytest.raises(FirmwareRefused, match=r"firmware 2\.0\.1.*major version 1"):
            drv.start()
        assert not drv.connected
        drv.close()


def test_missing_port_fails_start_with_one_line(tmp_path):
    drv = KobukiDriver(str(tmp_path / "absent"))
    with pytest.raises(KobukiError, match="cannot open Kobuki port") as err:
        drv.start()
    assert "\n" not in str(err.value)


def test_silent_base_fails_start(tmp_path):
    emu = KobukiEmulator(tmp_path / "k").start()
    emu.stall(10.0)
    try:
        drv = KobukiDriver(emu.port)
        with pytest.raises(KobukiError, match=r"no feedback.*switched on"):
            drv.start()
    finally:
        emu.close()


def test_commands_reach_the_base_at_least_20_hz(driver, emulator):
    driver.set_velocity(0.2, 0.5)
    wait_until(lambda: emulator.base_control == base_control(0.2, 0.5), timeout=0.1)
    before = len(emulator.commands(BaseControl))
    drive(driver, 0.2, 0.5, 0.5)
    sent = len(emulator.commands(BaseControl)) - before
    assert sent >= 10  # >= 20 Hz over 0.5 s (repeats included)
    driver.beep()
    wait_until(lambda: SoundSequence(Sequence.BUTTON) in emulator.commands(SoundSequence))


def test_odometry_follows_the_base(driver, emulator):
    wait_until(lambda: driver.odometry() is not None)
    drive(driver, 0.3, 0.4, 0.8)
    time.sleep(0.05)  # let the last frames arrive
    odo = driver.odometry()
    assert odo.x > 0.1
    assert odo.x == pytest.approx(emulator.x, abs=0.01)
    assert odo.y == pytest.approx(emulator.y, abs=0.01)
    assert odo.yaw == pytest.approx(emulator.yaw, abs=0.01)
    assert 0 < odo.stamp_ns <= time.monotonic_ns()


def test_command_timeout_zeroes_velocity(driver, emulator):
    drive(driver, 0.25, 0.0, 0.2)
    last_command = time.monotonic()
    assert emulator.base_control == BaseControl(250, 0)
    wait_until(lambda: emulator.base_control == BaseControl(0, 0), timeout=1.0)
    stopped_after = time.monotonic() - last_command
    assert 0.2 < stopped_after < 0.35
    assert driver.link().command_timed_out
    driver.set_velocity(0.1, 0.0)  # a new command moves again at once
    wait_until(lambda: emulator.base_control == BaseControl(100, 0), timeout=0.1)


def test_non_finite_velocity_commands_a_stop(driver, emulator):
    drive(driver, 0.2, 0.0, 0.1)
    driver.set_velocity(math.nan, 0.0)
    wait_until(lambda: emulator.base_control == BaseControl(0, 0), timeout=0.1)


def test_safety_inputs_propagate(driver, emulator):
    emulator.set_inputs(bumper=2, cliff=5, wheel_drop=1, battery_v=13.1)
    t = wait_until(lambda: driver.safety().bumper == 2, timeout=0.5)
    assert t < 0.1  # one feedback period plus scheduling
    s = driver.safety()
    assert (s.cliff, s.wheel_drop) == (5, 1) and s.battery_v == pytest.approx(13.1)
    assert s.stamp_ns > 0
    emulator.set_inputs(bumper=0, cliff=0, wheel_drop=0)
    wait_until(lambda: driver.safety().bumper == 0 and driver.safety().wheel_drop == 0)


def test_corrupted_bytes_are_counted_and_survived(driver, emulator):
    frames = driver.link().frames
    emulator.inject_garbage(bytes(range(256)) * 2)
    emulator.corrupt_next(3, "checksum")
    wait_until(lambda: driver.link().errors["bad_checksum"] >= 3)
    emulator.corrupt_next(3, "truncate")
    wait_until(
        lambda: driver.link().errors["bad_checksum"] + driver.link().errors["truncated"] >= 6
    )
    link = driver.link()
    assert link.errors["garbage_bytes"] >= 512
    assert link.connected and link.connects == 1
    wait_until(lambda: driver.link().frames > frames + 10)  # the stream goes on


def test_unplug_is_reported_at_once_and_replug_reconnects(driver, emulator):
    drive(driver, 0.1, 0.0, 0.3)
    unplugged = time.monotonic()
    emulator.unplug()
    assert wait_until(lambda: not driver.connected, timeout=1.0) < 0.1
    assert time.monotonic() - unplugged < 0.1
    assert any(why in driver.link().detail for why in ("link error", "cannot open"))
    time.sleep(1.2)  # several failed reopen attempts: the path is gone
    assert not driver.connected and "cannot open" in driver.link().detail
    emulator.replug()
    assert wait_until(lambda: driver.connected, timeout=3.0) < 2.0
    assert driver.link().connects == 2
    # the base kept its last command while unplugged (no watchdog): the driver stops it at once
    wait_until(lambda: emulator.base_control == BaseControl(0, 0), timeout=0.1)
    time.sleep(0.1)
    # the counters ran on meanwhile: the odometry keeps the motion made while unplugged
    assert emulator.x > 0.1
    assert driver.odometry().x == pytest.approx(emulator.x, abs=0.005)
    drive(driver, 0.2, 0.0, 0.2)
    assert emulator.base_control == BaseControl(200, 0)


def test_power_cycled_base_does_not_make_the_pose_jump(driver, emulator):
    drive(driver, 0.3, 0.5, 0.5)
    emulator.unplug()
    wait_until(lambda: not driver.connected)
    pose = driver.odometry()
    time.sleep(0.6)  # long enough that the counter jump alone looks like possible motion
    emulator.power_cycle()  # counters, gyro and clock start again from 0
    emulator.replug()
    wait_until(lambda: driver.connected, timeout=3.0)
    wait_until(lambda: driver.odometry().stamp_ns > pose.stamp_ns)
    after = driver.odometry()
    assert (after.x, after.y, after.yaw) == pytest.approx((pose.x, pose.y, pose.yaw), abs=0.02)


def test_stall_is_detected_by_feedback_age_and_recovers(driver, emulator):
    # link() as the reader thread sees it between the session's events and acting on them
    seen = []
    apply = driver._apply
    driver._apply = lambda out, *a, **k: (seen.append(driver.link()), apply(out, *a, **k))[1]
    emulator.stall(1.0)
    stalled = time.monotonic()
    wait_until(lambda: not driver.link().connected, timeout=1.5)
    lost_after = time.monotonic() - stalled
    assert "no feedback" in driver.link().detail
    assert lost_after > 0.45 and driver.link().feedback_age_s > 0.45
    wait_until(lambda: driver.connected, timeout=3.0)
    lost = [link for link in seen if not link.connected]
    assert lost and not any(link.detail.startswith("connected") for link in lost)
    assert seen[-1].detail.startswith("connected: ")


def test_raw_tap_sees_every_byte(emulator):
    taps = []
    drv = KobukiDriver(emulator.port, raw_tap=lambda d, t, b: taps.append((d, t, b)))
    drv.start()
    drive(drv, 0.1, 0.0, 0.2)
    drv.close()
    rx = b"".join(b for d, _, b in taps if d == "rx")
    tx = b"".join(b for d, _, b in taps if d == "tx")
    assert all(t > 0 for _, t, _ in taps)
    stamps = [t for _, t, _ in taps]
    assert stamps == sorted(stamps)
    assert len(feedback_parser().feed(rx)) >= drv.link().frames - 1
    commands = [c for f in command_parser().feed(tx) for c in f.commands]
    assert BaseControl(100, 0) in commands and commands[-1] == BaseControl(0, 0)  # close stops


def test_controller_gains_round_trip(emulator):
    rx = bytearray()

    def answers():
        return [f.controller_info for f in feedback_parser().feed(bytes(rx)) if f.controller_info]

    def tap(direction, stamp, data):
        if direction == "rx":
            rx.extend(data)

    with KobukiDriver(emulator.port, raw_tap=tap) as drv:
        drv.send(SetControllerGain(1, 120_000, 50, 1_500))
        drv.send(GetControllerGain())
        wait_until(lambda: emulator.gains == ControllerInfo(1, 120_000, 50, 1_500))
        wait_until(answers)
    assert answers() == [ControllerInfo(1, 120_000, 50, 1_500)]


def test_failing_raw_tap_does_not_break_the_link(emulator):
    def tap(direction, stamp, data):
        raise RuntimeError("disk full")

    with KobukiDriver(emulator.port, raw_tap=tap) as drv:
        wait_until(lambda: drv.link().frames > 5)
        assert drv.connected and drv.link().tap_errors > 5


def test_close_stops_the_base_and_is_idempotent(emulator):
    drv = KobukiDriver(emulator.port)
    drv.start()
    drive(drv, 0.3, 0.0, 0.1)
    drv.close()
    drv.close()
    time.sleep(0.05)
    assert emulator.base_control == BaseControl(0, 0)
    assert drv.link().detail == "closed" and not drv.connected


def test_emulator_command_line(tmp_path):
    link = tmp_path / "kobuki"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sli.drivers.kobuki.emulator", "--link", str(link)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert str(link) in proc.stdout.readline()
        with KobukiDriver(str(link)) as drv:
            assert str(drv.info().firmware) == "1.2.0"
    finally:
        proc.terminate()
        assert proc.wait(5) == 0
    assert not link.exists()
    bad = subprocess.run(
        [sys.executable, "-m", "sli.drivers.kobuki.emulator", "--firmware", "x"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "version must look like" in bad.stderr


def test_commands_after_close_write_nowhere(tmp_path):
    """After close() the wake-up pipe's descriptor numbers may be reused by other files: a late
    command must not write into them."""
    with KobukiEmulator(link=str(tmp_path / "kobuki")) as emulator:
        driver = KobukiDriver(emulator.port)
        driver.start()
        wake_fd = driver._wake_w  # the number another file will get once it is free
        driver.close()
    reused_r, reused_w = os.pipe()
    os.dup2(reused_w, wake_fd)  # another file now owns that number
    try:
        driver.set_velocity(0.1, 0.0)
        driver.beep()
        os.set_blocking(reused_r, False)
        with pytest.raises(BlockingIOError):
            os.read(reused_r, 16)
    finally:
        for fd in {reused_r, reused_w, wake_fd}:
            os.close(fd)
