"""ScipSession against the Hokuyo emulator in-process, on a virtual clock: the driver's whole
protocol (set-up from every bad start state, time sync, streaming, recovery) without a port,
a thread or a sleep."""

from __future__ import annotations

import numpy as np
import pytest

from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.hokuyo.scip import ScanRequest, encode_reply, scan_data_lines
from sli.drivers.hokuyo.session import ScipSession
from sli.drivers.in_process import InProcessLink, VirtualClock
from sli.drivers.replay_devices import HokuyoReplay

MODELS = {"UTM-30LX": 1081, "URG-04LX": 682}


def link_to(model: str = "UTM-30LX", session: ScipSession | None = None, **emulator_args):
    clock = VirtualClock()
    emulator = HokuyoEmulator(model, clock=clock, **emulator_args)
    link = InProcessLink(session or ScipSession(), emulator, clock)
    link.open()
    return link, emulator


def kinds(link: InProcessLink) -> list[str]:
    return [e.kind for e in link.events]


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("start_state", ["boot", "streaming", "time_adjust"])
def test_set_up_from_every_start_state_then_scans_at_the_scan_rate(model, start_state):
    link, emulator = link_to(model, start_state=start_state)
    link.run_until(lambda: len(link.scans) >= 10, timeout_s=5.0)
    commands = list(emulator.commands)
    assert commands[0] == b"QT"
    second = {"time_adjust": b"TM2", "streaming": b"QT"}.get(start_state)
    if second is None:
        second = b"SCIP2.0" if model == "URG-04LX" else b"VV"
    assert commands[1] == second
    assert commands.count(b"TM1") == 8 and commands[-1].startswith(b"MD")
    assert link.session.state == "streaming" and kinds(link) == ["streaming"]
    geometry = emulator.geometry
    sent = {r.step0_ns: r for r in emulator.scans}
    for scan in link.scans:
        assert len(scan.ranges) == len(scan.angles) == MODELS[model]
        # no latency in-process: the stamp is step 0 to within the sensor's 1 ms resolution
        record = min(sent.values(), key=lambda r: abs(r.step0_ns - scan.stamp_ns))
        assert abs(scan.stamp_ns - record.step0_ns) <= 1_000_000
        np.testing.assert_array_equal(scan.ranges, geometry.ranges_m(record.values))
    periods = np.diff([s.stamp_ns for s in link.scans]) / 1e9
    assert np.allclose(periods, geometry.scan_period_s, atol=0.002)


def test_a_reply_for_another_step_range_is_a_fault_then_streaming_resumes():
    link, emulator = link_to()
    link.run_until(lambda: link.scans, timeout_s=5.0)
    foreign = ScanRequest("MD", 0, 539, 1, 0, 0)
    values = np.full(foreign.n_values, 1500)
    emulator.inject_garbage(encode_reply(foreign.command(), "99", scan_data_lines(9, values, 3)))
    link.run_until(lambda: "fault" in kinds(link), timeout_s=1.0)
    fault = next(e for e in link.events if e.kind == "fault")
    assert fault.detail == "scan reply MD0000053901000 does not match the request MD0000108001000"
    before = len(link.scans)
    link.run_until(lambda: len(link.scans) > before, timeout_s=3.0)
    assert all(len(s.ranges) == 1081 for s in link.scans)
    errors = link.session.errors()
    assert errors["mismatched_replies"] == 1 and errors["recoveries"] == 1


def test_a_stall_is_a_fault_and_a_long_one_makes_the_session_give_up():
    link, emulator = link_to(session=ScipSession(max_failures=2))
    link.run_until(lambda: link.scans, timeout_s=5.0)
    emulator.stall(0.5)
    link.run_until(lambda: "fault" in kinds(link), timeout_s=1.0)
    assert link.session.errors()["stalls"] == 1
    assert next(e for e in link.events if e.kind == "fault").detail.startswith("no scan for")
    before = len(link.scans)
    link.run_until(lambda: len(link.scans) > before, timeout_s=5.0)  # set up again
    emulator.stall(60.0)
    link.run_until(lambda: not link.session.running, timeout_s=30.0)
    assert kinds(link)[-1] == "gave_up" and link.session.state == "gave_up"


def test_a_passive_session_on_the_recorded_bytes_publishes_the_same_scans():
    link, emulator = link_to()
    emulator.corrupt_scans(1)  # a recovery on the way
    link.run_until(lambda: len(link.scans) >= 20, timeout_s=10.0)
    assert link.session.errors()["recoveries"] == 1
    replay = HokuyoReplay()
    replayed = []
    for direction, stamp, data in link.wire:
        replay.feed(direction, stamp, data)
        if replay.scan is not None and (not replayed or replayed[-1] is not replay.scan):
            replayed.append(replay.scan)
    assert [s.stamp_ns for s in replayed] == [s.stamp_ns for s in link.scans]
    for ours, theirs in zip(replayed, link.scans, strict=True):
        np.testing.assert_array_equal(ours.ranges, theirs.ranges)


LOOP_PERIOD_S = 1 / 60  # the runtime's tick: it reads the laser's status this often


def loop_ticks(link: InProcessLink, seconds: float):
    """The virtual instants at which a 60 Hz loop would ask for the laser's status."""
    end = link.clock() + int(seconds * 1e9)
    while link.clock() < end:
        link.run_for(LOOP_PERIOD_S)
        yield link.clock()


@pytest.mark.parametrize("model", MODELS)
def test_a_sensor_gone_quiet_is_silent_at_the_first_tick_past_three_scan_periods(model):
    link, emulator = link_to(model)
    link.run_until(lambda: link.scans, timeout_s=5.0)
    session = link.session
    assert not any(session.silent(now) for now in loop_ticks(link, 2.0))  # scans come on time
    emulator.stall(2.0)
    last_scan = session.last_scan_received_ns
    assert last_scan is not None
    silent_at = next(now for now in loop_ticks(link, 2.0) if session.silent(now))
    blind_s = (silent_at - last_scan) / 1e9
    period = emulator.geometry.scan_period_s
    assert 3 * period < blind_s <= 3 * period + LOOP_PERIOD_S
    if model == "UTM-30LX":
        assert blind_s <= 0.1  # the loop stops the robot at this tick
    assert session.state == "streaming" and session.errors()["stalls"] == 0  # no recovery yet
