"""KobukiSession against the Kobuki emulator in-process, on a virtual clock: handshake, command
schedule and timeouts, the stop on a lost link, and what a reconnection does to the odometry,
without a port, a thread or a sleep."""

from __future__ import annotations

import math

import pytest

from sli.drivers.in_process import InProcessLink, VirtualClock
from sli.drivers.kobuki.codec import BaseControl, RequestExtra
from sli.drivers.kobuki.commands import base_control
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.kobuki.session import STOP, KobukiSession
from sli.drivers.replay_devices import KobukiReplay


def link_to(**emulator_args) -> tuple[InProcessLink, KobukiEmulator]:
    clock = VirtualClock()
    emulator = KobukiEmulator(clock=clock, **emulator_args)
    link = InProcessLink(KobukiSession(), emulator, clock)
    link.open()
    link.run_until(lambda: link.session.connected, timeout_s=1.0)
    return link, emulator


def drive(link: InProcessLink, v: float, omega: float, seconds: float) -> None:
    """A loop that commands every 20 ms, as the runtime does."""
    end = link.clock() + int(seconds * 1e9)
    while link.clock() < end:
        link.session.set_command(base_control(v, omega), link.clock())
        link.run_for(0.02)


def kinds(link: InProcessLink) -> list[str]:
    return [e.kind for e in link.events]


def test_handshake_then_stop_then_the_command_at_the_send_rate():
    link, emulator = link_to()
    assert kinds(link) == ["connected"]
    assert str(link.session.info) == "hardware 1.0.4, firmware 1.2.0, id 1d3e1a2b-33415252-20313836"
    assert emulator.commands(BaseControl)[0] == STOP  # nothing from before is resumed
    start = link.clock()
    drive(link, 0.3, 0.0, 1.0)
    commands = [(t, c) for t, c in emulator.received if t > start and isinstance(c, BaseControl)]
    assert len(commands) >= 45  # ≥ 50 Hz, the base wants ≥ 20 Hz
    assert commands[-1][1] == base_control(0.3, 0.0)
    odom = link.session.odometry
    assert odom is not None and odom.x == pytest.approx(0.3, abs=0.03)


def test_a_quiet_user_gets_a_stop_after_the_command_timeout():
    link, emulator = link_to()
    drive(link, 0.3, 0.0, 0.2)
    last_command = link.clock()
    link.session.set_command(base_control(0.3, 0.0), last_command)
    link.run_until(lambda: emulator.base_control == STOP, timeout_s=1.0)
    assert link.session.command_timed_out
    stopped_at = next(t for t, c in emulator.received if t > last_command and c == STOP)
    assert 0.25 <= (stopped_at - last_command) / 1e9 <= 0.25 + 0.021


def test_lost_feedback_writes_a_stop_before_the_link_is_given_up():
    link, emulator = link_to()
    drive(link, 0.3, 0.0, 0.3)
    emulator.stall(2.0)
    silent_from = link.clock()
    while link.session.active:  # the user keeps asking for speed
        link.session.set_command(base_control(0.3, 0.0), link.clock())
        link.run_for(0.01)
    assert kinds(link)[-1] == "lost"
    assert link.events[-1].detail.startswith("no feedback from")
    assert 0.5 <= (link.clock() - silent_from) / 1e9 <= 0.5 + 0.04
    assert emulator.base_control == STOP  # the base heard it: the last thing it got


@pytest.mark.parametrize("power_cycle", [False, True], ids=["same base", "power-cycled"])
def test_reconnection_resumes_the_same_base_and_rebaselines_a_reset_one(power_cycle):
    link, emulator = link_to()
    drive(link, 0.2, 0.5, 1.0)
    link.plugged = False  # the cable is out; the base drives on with its last command
    emulator.base_control = base_control(0.2, 0.0)
    before = link.session.odometry
    true_before = (emulator.x, emulator.y)
    link.run_until(lambda: not link.session.active, timeout_s=1.0)
    if power_cycle:
        emulator.power_cycle()
    link.run_for(0.5)
    link.plugged = True
    link.open()
    link.run_until(lambda: link.session.connected, timeout_s=1.0)
    link.run_for(0.1)
    after = link.session.odometry
    assert before is not None and after is not None
    moved = math.hypot(after.x - before.x, after.y - before.y)
    if power_cycle:
        assert moved < 0.01  # re-baselined: the pose goes on from where it was
    else:
        true_moved = math.hypot(emulator.x - true_before[0], emulator.y - true_before[1])
        assert moved == pytest.approx(true_moved, abs=0.02)  # the motion meanwhile is kept
    assert kinds(link).count("connected") == 2


def test_a_firmware_other_than_1_is_refused():
    clock = VirtualClock()
    link = InProcessLink(KobukiSession(), KobukiEmulator(clock=clock, firmware=(2, 0, 1)), clock)
    link.open()
    link.run_until(lambda: not link.session.active, timeout_s=1.0)
    (event,) = link.events
    assert event.kind == "refused" and "firmware 2.0.1" in event.detail
    assert not link.session.connected


def test_a_passive_session_on_the_recorded_bytes_derives_the_same_odometry():
    link, emulator = link_to()
    drive(link, 0.2, 0.4, 0.5)
    link.plugged = False
    link.run_until(lambda: not link.session.active, timeout_s=1.0)
    link.plugged = True
    link.open()
    link.run_until(lambda: link.session.connected, timeout_s=1.0)
    drive(link, 0.2, -0.4, 0.5)
    replay = KobukiReplay()
    for direction, stamp, data in link.wire:
        replay.feed(direction, stamp, data)
    assert replay.odometry == link.session.odometry
    assert sum(isinstance(c, RequestExtra) for _, c in emulator.received) >= 2
