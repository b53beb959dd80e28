"""The Hokuyo driver over real pseudo-terminals against the emulator, for both models.

The driver opens a symlink to the pty slave, as it opens udev's /dev/hokuyo on the robot.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from zenoh_loopback import wait_for

from sli.drivers.base import Scan
from sli.drivers.hokuyo.decode import decode_bytes
from sli.drivers.hokuyo.device import HokuyoDevice
from sli.drivers.hokuyo.emulator import HokuyoEmulator

MODELS = {"UTM-30LX": (1081, 40.0), "URG-04LX": (682, 10.0)}
STAMP_TOLERANCE_NS = 5_000_000


@pytest.fixture
def rig(tmp_path) -> Iterator:
    """rig(model, **emulator_args, device=dict(...)) → (emulator, device); all closed after."""
    made: list = []

    def make(model: str = "UTM-30LX", device: dict | None = None, **kwargs):
        emulator = HokuyoEmulator(model, link=tmp_path / "hokuyo", **kwargs).start()
        made.append(emulator)
        driver = HokuyoDevice(emulator.port, **(device or {}))
        made.append(driver)
        driver.start()
        return emulator, driver

    yield make
    for thing in reversed(made):
        thing.close()


def _collect(device: HokuyoDevice, seconds: float) -> list[tuple[Scan, int]]:
    """Scans as the runtime would see them, with the host time each was first seen."""
    out: list[tuple[Scan, int]] = []
    last = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        scan = device.wait_scan(0.5, newer_than_ns=last)
        if scan is None:
            break
        out.append((scan, time.monotonic_ns()))
        last = scan.stamp_ns
    return out


def _true_step0(emulator: HokuyoEmulator, stamp_ns: int):
    records = list(emulator.scans)
    return min(records, key=lambda r: abs(r.step0_ns - stamp_ns))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("start_state", ["boot", "streaming", "time_adjust"])
def test_connect_sequence_from_each_start_state(rig, model, start_state):
    emulator, device = rig(model, start_state=start_state)
    assert device.wait_streaming(5.0), device.status()
    commands = list(emulator.commands)
    assert commands[0] == b"QT"
    if start_state == "time_adjust":
        assert commands[1] == b"TM2"  # QT answered 0E: stuck in time-adjust mode
    elif start_state == "streaming":
        assert commands[1] == b"QT"  # the stream was stopped and drained, then QT again
    elif model == "URG-04LX":
        assert commands[1] == b"SCIP2.0"  # boots in SCIP 1.1
    else:
        assert commands[1] == b"VV"
    n_steps, _ = MODELS[model]
    info = device.info
    assert info is not None and info.geometry.n_steps == n_steps
    assert info.version["PROT"] == "SCIP 2.0" and model in info.parameters["MODL"]
    assert "LASR" in info.state
    scan = device.latest_scan()
    assert scan is not None and scan.ranges.shape == scan.angles.shape == (n_steps,)
    status = device.status()
    assert status.connected and status.streaming and status.model.startswith(model)
    assert status.errors["checksum"] == status.errors["malformed"] == 0


@pytest.mark.parametrize("model", MODELS)
def test_md_scans_arrive_at_the_scan_rate_with_correct_ranges_and_stamps(rig, model):
    emulator, device = rig(model)
    assert device.wait_streaming(5.0)
    _, rate = MODELS[model]
    seen = _collect(device, 1.5 if rate > 20 else 2.5)
    assert len(seen) >= (1.2 if rate > 20 else 2.2) * rate
    geometry = device.info.geometry
    period_ns = geometry.scan_period_s * 1e9
    stamps = np.array([s.stamp_ns for s, _ in seen])
    gaps = np.diff(stamps)
    assert np.median(gaps) == pytest.approx(period_ns, rel=0.02)
    assert device.status().scans_per_s == pytest.approx(rate, rel=0.15)
    for scan, seen_ns in seen:
        assert scan.stamp_ns < seen_ns  # never from the future
        record = _true_step0(emulator, scan.stamp_ns)
        assert abs(scan.stamp_ns - record.step0_ns) < STAMP_TOLERANCE_NS
        sent = record.values
        valid = (sent >= geometry.dmin_mm) & (sent <= geometry.dmax_mm)
        no_return = sent == 1 if model == "UTM-30LX" else np.zeros_like(valid)  # its code 1
        assert np.array_equal(np.isposinf(scan.ranges), no_return)
        assert np.array_equal(np.isnan(scan.ranges), ~valid & ~no_return)
        np.testing.assert_allclose(scan.ranges[valid], sent[valid] / 1000.0, rtol=1e-6)
    # the emulator's room has a doorway (nothing within range) and a glass pane (invalid)
    assert np.isnan(scan.ranges).any()
    assert np.isposinf(scan.ranges).any() == (model == "UTM-30LX")
    scan = seen[-1][0]
    assert scan.angles[0] == pytest.approx(geometry.step_angle(geometry.amin), abs=1e-6)
    assert scan.angles[-1] == pytest.approx(geometry.step_angle(geometry.amax), abs=1e-6)
    assert (scan.range_min, scan.range_max) == (geometry.range_min_m, geometry.range_max_m)
    assert scan.ranges.dtype == scan.angles.dtype == np.float32


def test_time_sync_holds_across_the_24_bit_wrap(rig):
    emulator, device = rig(start_time_ms=(1 << 24) - 700, clock_skew_ppm=300)
    assert device.wait_streaming(5.0)
    seen = _collect(device, 1.5)
    sent_ms = [r.sensor_ms for r in emulator.scans]
    assert max(sent_ms) > (1 << 24) - 500 and min(sent_ms) < 500  # the counter did wrap
    stamps = np.array([s.stamp_ns for s, _ in seen])
    assert np.all(np.diff(stamps) > 0.5 * 25e6)
    for scan, _ in seen:
        record = _true_step0(emulator, scan.stamp_ns)
        assert abs(scan.stamp_ns - record.step0_ns) < STAMP_TOLERANCE_NS


def test_faults_are_survived_and_counted(rig):
    emulator, device = rig()
    assert device.wait_streaming(5.0)

    def resumed(after_ns: int) -> bool:
        return device.wait_scan(2.0, newer_than_ns=after_ns) is not None

    emulator.inject_garbage(b"\x00\xffnoise\r\n#%&")  # a garbage line, then junk before an echo
    assert resumed(time.monotonic_ns())
    emulator.corrupt_scans(1)
    assert resumed(time.monotonic_ns() + 100_000_000)
    emulator.truncate_scans(1)
    assert resumed(time.monotonic_ns() + 100_000_000)
    errors = device.status().errors
    assert errors["unexpected"] >= 1 and errors["garbage_bytes"] >= 4
    assert errors["checksum"] >= 1
    assert errors["truncated"] + errors["malformed"] >= 1
    assert errors["recoveries"] >= 2  # QT + drain after each broken scan
    assert device.status().streaming


def test_stall_ages_the_scan_then_streaming_recovers(rig):
    emulator, device = rig(device={"answer_timeout_s": 0.1, "max_failures": 2})
    assert device.wait_streaming(5.0)
    emulator.stall(1.5)
    stalled_at = time.monotonic_ns()
    time.sleep(0.1)
    before = device.latest_scan()
    age = time.monotonic_ns() - before.stamp_ns
    assert age > 100_000_000  # a runtime checking scan age stops the robot in time
    time.sleep(0.6)
    assert device.latest_scan() is before  # no new scans while stalled
    status = device.status()
    assert not status.streaming and status.errors["stalls"] == 1
    returned = stalled_at + 1_500_000_000
    scan = device.wait_scan(3.5, newer_than_ns=before.stamp_ns)
    assert scan is not None
    assert time.monotonic_ns() - returned < 2_000_000_000
    assert device.status().errors["reconnects"] >= 1  # consecutive failures: port reopened


def test_a_silent_sensor_is_down_long_before_the_stall_recovery(rig):
    emulator, device = rig(device={"stall_timeout_s": 5.0})  # no recovery during the test
    assert device.wait_streaming(5.0)
    assert device.device_status().connected
    emulator.stall(2.0)
    assert wait_for(lambda: not device.device_status().connected, 1.5), device.status()
    status = device.status()
    assert status.state == "streaming" and status.silent  # down for silence, not a fault
    assert "no scan for 3 scan periods" in device.device_status().detail
    assert wait_for(lambda: device.device_status().connected, 5.0), device.status()
    assert device.status().errors["stalls"] == device.status().errors["recoveries"] == 0


@pytest.mark.parametrize("model", MODELS)
def test_unplug_is_reported_and_the_driver_reconnects(rig, model):
    emulator, device = rig(model)
    assert device.wait_streaming(5.0)
    emulator.unplug()
    deadline = time.monotonic() + 1.0
    while device.status().state != "disconnected" and time.monotonic() < deadline:
        time.sleep(0.01)
    status = device.status()
    assert status.state == "disconnected" and not status.connected
    assert status.errors["port_errors"] == 1
    assert not device.device_status().connected
    time.sleep(0.8)  # the driver keeps retrying the vanished path
    assert device.status().state == "disconnected"
    last = device.latest_scan().stamp_ns
    emulator.replug()
    replugged = time.monotonic_ns()
    scan = device.wait_scan(2.5, newer_than_ns=last)
    assert scan is not None and time.monotonic_ns() - replugged < 2_000_000_000
    assert device.status().streaming and device.status().errors["reconnects"] >= 1


def test_raw_tap_sees_every_byte_both_ways(rig):
    taps: list[tuple[str, int, bytes]] = []
    _, device = rig(device={"raw_tap": lambda d, t, b: taps.append((d, t, b))})
    assert device.wait_streaming(5.0)
    _collect(device, 0.3)
    device.close()
    directions = {d for d, _, _ in taps}
    assert directions == {"rx", "tx"}
    stamps = [t for _, t, _ in taps]
    assert stamps == sorted(stamps)
    tx = b"".join(b for d, _, b in taps if d == "tx")
    assert tx.startswith(b"QT\nVV\nPP\nII\nTM0\nTM1\n") and b"MD0000108001000\n" in tx
    assert tx.endswith(b"QT\n")  # close() leaves the laser off
    records, errors = decode_bytes(b"".join(b for d, _, b in taps if d == "rx"))
    scans = [r for r in records if r["command"] == "MD" and r["status"] == "99"]
    assert len(scans) >= 5 and errors["checksum"] == 0
    assert len(scans[0]["ranges"]) == 1081 and "angle_min" in scans[0]  # PP was captured too


def test_a_raising_tap_does_not_stop_the_driver(rig):
    def bad_tap(*_args) -> None:
        raise RuntimeError("recorder bug")

    _, device = rig(device={"raw_tap": bad_tap})
    assert device.wait_streaming(5.0)
    assert device.status().errors["tap_errors"] > 0


def test_close_stops_the_stream(rig):
    emulator, device = rig("URG-04LX")
    assert device.wait_streaming(5.0)
    device.close()
    deadline = time.monotonic() + 1.0
    while emulator.streaming and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not emulator.streaming
    assert device.status().state == "stopped"
    device.close()  # twice is fine
