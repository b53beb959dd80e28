"""SafetySupervisor: every stop triggered on purpose, latches, acceleration limits, events."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan, Tracks
from sli.runtime.safety import SafeCommand, SafetyConfig, SafetyEvent, SafetySupervisor

S = 1_000_000_000  # ns per second
TICK = S // 60
FAST = SafetyConfig(v_accel=1e6, v_decel=1e6, w_accel=1e6, w_decel=1e6)  # no ramps


def scan(stamp):
    return Scan(np.ones(3, np.float32), np.zeros(3, np.float32), stamp, 0.1, 30.0)


def odom(stamp):
    return Odometry(0.0, 0.0, 0.0, 0.0, 0.0, stamp)


def tick(sup, now, v=0.3, w=0.2, **readings) -> SafeCommand:
    """One update with fresh readings at `now` unless a reading is given."""
    args = {
        "scan": scan(now),
        "odometry": odom(now),
        "tracks": Tracks(stamp_ns=now),
        "safety": SafetyInputs(battery_v=16.0, stamp_ns=now),
    }
    args.update(readings)
    return sup.update(now, v, w, **args)


def running(config=FAST):
    """A supervisor that has ticked once (the first tick has no dt to ramp with)."""
    sup = SafetySupervisor(config)
    tick(sup, 0)
    return sup


def test_clean_readings_drive():
    cmd = tick(running(), TICK)
    assert cmd == SafeCommand(0.3, 0.2, False, (), ())


@pytest.mark.parametrize(
    "v,w,expected", [(5.0, 2.0, (0.6, 0.9)), (-1.0, -2.0, (0.0, -0.9)), (0.4, -0.5, (0.4, -0.5))]
)
def test_clamped_to_the_action_bounds(v, w, expected):
    cmd = tick(running(), TICK, v, w)
    assert (cmd.v, cmd.omega) == pytest.approx(expected) and not cmd.stopped


def test_linear_acceleration_and_deceleration_limits():
    sup = SafetySupervisor()
    assert tick(sup, 0, 0.6, 0.0).v == 0.0  # first tick: no dt yet
    vs = [tick(sup, i * TICK, 0.6, 0.0).v for i in range(1, 61)]
    np.testing.assert_allclose(np.diff(vs), 0.5 * TICK / S, rtol=1e-9)  # 0.5 m/s² up
    assert vs[-1] == pytest.approx(0.5, rel=1e-6)
    vs = [tick(sup, i * TICK, 0.0, 0.0).v for i in range(61, 91)]
    np.testing.assert_allclose(np.diff(vs), -0.6 * TICK / S, rtol=1e-9)  # 0.6 m/s² down
    assert vs[-1] == pytest.approx(0.5 - 30 * 0.6 / 60, rel=1e-6)


def test_angular_limits_grow_slower_than_they_shrink_and_flip_sign():
    sup = running(SafetyConfig())
    w = [tick(sup, i * TICK, 0.0, -0.9).omega for i in range(1, 6)]
    assert w[0] == pytest.approx(-3.5 / 60) and w[4] == pytest.approx(-5 * 3.5 / 60)
    # reversing: the magnitude shrinks first, at 4.2 rad/s²
    back = tick(sup, 6 * TICK, 0.0, 0.9).omega
    assert back == pytest.approx(w[4] + 4.2 / 60)


def test_a_long_gap_ramps_as_max_dt():
    sup = running(SafetyConfig())
    assert tick(sup, 5 * S, 0.6, 0.0).v == pytest.approx(0.5 * 0.1)


def test_stop_is_immediate_and_restart_ramps_from_zero():
    sup = running(SafetyConfig())
    for i in range(1, 121):
        cmd = tick(sup, i * TICK, 0.6, 0.9)
    assert cmd.v == pytest.approx(0.6) and cmd.omega == pytest.approx(0.9)
    sup.trigger_estop("test")
    stop = tick(sup, 121 * TICK, 0.6, 0.9)
    assert (stop.v, stop.omega, stop.stopped) == (0.0, 0.0, True)  # no deceleration ramp
    sup.release_estop()
    again = tick(sup, 122 * TICK, 0.6, 0.9)
    assert again.v == pytest.approx(0.5 / 60) and not again.stopped


def test_estop_latches_until_released():
    sup = running()
    sup.trigger_estop("zenoh sli/sim/estop")
    for i in range(1, 200):
        assert tick(sup, i * TICK).reasons == ("estop",)
    assert sup.state()["estop"] == "zenoh sli/sim/estop"
    sup.release_estop()
    assert not tick(sup, 200 * TICK).stopped


@pytest.mark.parametrize("field,bits", [("bumper", 2), ("cliff", 4), ("wheel_drop", 1)])
def test_contacts_latch_until_held_clear_for_one_second(field, bits):
    sup = running()
    hit = SafetyInputs(**{field: bits}, battery_v=16.0)
    clear = SafetyInputs(battery_v=16.0)
    assert tick(sup, 1 * S, safety=hit).reasons == (field,)
    assert tick(sup, 2 * S, safety=clear).reasons == (field,)  # clear since 2 s
    assert tick(sup, 2 * S + S // 2, safety=hit).reasons == (field,)  # bounced: hold restarts
    assert tick(sup, 3 * S, safety=clear).reasons == (field,)  # clear since 3 s
    assert tick(sup, 4 * S - 1, safety=clear).reasons == (field,)  # 0.999999999 s
    assert sup.state()["latched"] == [field]
    assert tick(sup, 4 * S, safety=clear).reasons == ()  # held clear for 1 s
    assert sup.state()["latched"] == []


def test_battery_stop_warning_and_recovery():
    sup = running()
    assert tick(sup, TICK, safety=SafetyInputs(battery_v=14.5)).warnings == ()
    low = tick(sup, 2 * TICK, safety=SafetyInputs(battery_v=14.0))
    assert not low.stopped and low.warnings == ("battery_low",)
    dead = tick(sup, 3 * TICK, safety=SafetyInputs(battery_v=13.2))
    assert dead.reasons == ("battery_critical",) and dead.warnings == ("battery_low",)
    # the voltage recovers a little once the motors stop: still stopped
    assert tick(sup, 4 * TICK, safety=SafetyInputs(battery_v=13.8)).reasons == ("battery_critical",)
    assert tick(sup, 5 * TICK, safety=SafetyInputs(battery_v=14.0)).stopped
    charged = tick(sup, 6 * TICK, safety=SafetyInputs(battery_v=15.0))
    assert not charged.stopped and charged.warnings == ()


@pytest.mark.parametrize("battery", [None, math.nan])
def test_unreported_battery_is_not_a_stop(battery):
    assert not tick(running(), TICK, safety=SafetyInputs(battery_v=battery)).stopped


def test_stale_scan():
    sup = running()
    now = 10 * S
    assert not tick(sup, now, scan=scan(now - S // 5)).stopped  # exactly 0.2 s: still fresh
    assert tick(sup, now, scan=scan(now - S // 5 - 1)).reasons == ("scan_stale",)
    assert tick(sup, now, scan=None).reasons == ("scan_stale",)
    assert not tick(sup, now, scan=scan(now + S)).stopped  # a stamp from the future: fresh


def test_stale_odometry():
    sup = running()
    now = 10 * S
    assert not tick(sup, now, odometry=odom(now - S // 10)).stopped
    assert tick(sup, now, odometry=odom(now - S // 10 - 1)).reasons == ("odometry_stale",)
    assert tick(sup, now, odometry=None).reasons == ("odometry_stale",)


def test_stale_tracks_only_with_a_pedestrian_source():
    now = 10 * S
    old = Tracks(stamp_ns=now - S)
    assert not tick(running(), now, tracks=old).stopped
    assert not tick(running(), now, tracks=None).stopped
    sup = running(SafetyConfig(tracks_required=True))
    assert not tick(sup, now, tracks=Tracks(stamp_ns=now - S // 2)).stopped
    assert tick(sup, now, tracks=old).reasons == ("tracks_stale",)
    assert tick(sup, now, tracks=None).reasons == ("tracks_stale",)


def test_configurable_timeouts():
    sup = running(SafetyConfig(scan_timeout_s=1.0, odometry_timeout_s=1.0))
    now = 10 * S
    assert not tick(sup, now, scan=scan(now - S // 2), odometry=odom(now - S // 2)).stopped


def test_disconnected_device():
    devices = [DeviceStatus("kobuki", True), DeviceStatus("hokuyo", False, "no reply")]
    cmd = tick(running(), TICK, devices=devices)
    assert cmd.reasons == ("device_disconnected:hokuyo",)


@pytest.mark.parametrize("v,w", [(math.nan, 0.0), (0.1, math.inf), (-math.inf, math.nan)])
def test_non_finite_action(v, w):
    cmd = tick(running(), TICK, v, w)
    assert cmd.reasons == ("action_nonfinite",) and (cmd.v, cmd.omega) == (0.0, 0.0)


def test_goal_reached_and_no_goal():
    assert tick(running(), TICK, goal_reached=True).reasons == ("goal_reached",)
    assert tick(running(), TICK, has_goal=False).reasons == ("no_goal",)


def test_first_tick_without_readings_names_every_missing_input():
    cmd = SafetySupervisor(SafetyConfig(tracks_required=True)).update(
        0, 0.3, 0.0, scan=None, odometry=None, tracks=None, safety=SafetyInputs()
    )
    assert cmd.reasons == ("scan_stale", "odometry_stale", "tracks_stale")


def test_several_reasons_at_once_and_events():
    sup = running()
    assert sup.pop_events() == []
    sup.trigger_estop()
    tick(sup, TICK, safety=SafetyInputs(bumper=1, battery_v=13.9))
    assert sup.pop_events() == [
        SafetyEvent(TICK, "estop", True, "stop"),
        SafetyEvent(TICK, "bumper", True, "stop"),
        SafetyEvent(TICK, "battery_low", True, "warning"),
    ]
    tick(sup, 2 * TICK, safety=SafetyInputs(bumper=1, battery_v=13.9))
    assert sup.pop_events() == []  # nothing changed
    sup.release_estop()
    cmd = tick(sup, 3 * TICK, safety=SafetyInputs(battery_v=16.0))
    assert cmd.reasons == ("bumper",)  # still held clear for less than 1 s
    assert sup.pop_events() == [
        SafetyEvent(3 * TICK, "estop", False, "stop"),
        SafetyEvent(3 * TICK, "battery_low", False, "warning"),
    ]
    tick(sup, 3 * TICK + S)
    assert sup.pop_events() == [SafetyEvent(3 * TICK + S, "bumper", False, "stop")]
    assert sup.state() == {
        "stopped": False,
        "reasons": [],
        "warnings": [],
        "estop": None,
        "latched": [],
    }


@pytest.mark.parametrize(
    "kwargs",
    [
        {"v_min": 1.0, "v_max": 0.5},
        {"v_accel": 0.0},
        {"scan_timeout_s": -1.0},
        {"battery_stop_v": 15.0, "battery_warn_v": 14.0},
    ],
)
def test_config_validation(kwargs):
    with pytest.raises(ValueError):
        SafetyConfig(**kwargs)
