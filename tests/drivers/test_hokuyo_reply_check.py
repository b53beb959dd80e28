"""The Hokuyo driver checks every scan reply against its own MD request: a reply for another
step range, cluster or count is a bad scan (counted, reported), never a crash."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sli.drivers.hokuyo.device import HokuyoDevice
from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.hokuyo.scip import ScanRequest, encode_reply, scan_data_lines


@pytest.fixture
def streaming(tmp_path):
    emulator = HokuyoEmulator("UTM-30LX", link=tmp_path / "hokuyo").start()
    device = HokuyoDevice(emulator.port)
    device.start()
    assert device.wait_streaming(5.0), device.status()
    yield emulator, device
    device.close()
    emulator.close()


def _md_reply(request: ScanRequest) -> bytes:
    values = np.full(request.n_values, 1500)
    return encode_reply(request.command(), "99", scan_data_lines(1234, values, 3))


@pytest.mark.parametrize(
    "foreign",
    [
        ScanRequest("MD", 0, 539, 1, 0, 0),  # 540 steps instead of 1081
        ScanRequest("MD", 0, 1080, 3, 0, 0),  # another cluster
        ScanRequest("MD", 0, 1080, 1, 0, 7),  # scans remaining of a request for a few
    ],
    ids=["range", "cluster", "count"],
)
def test_a_reply_for_another_request_is_a_bad_scan(streaming, foreign):
    emulator, device = streaming
    emulator.inject_garbage(_md_reply(foreign))
    deadline = time.monotonic() + 5.0
    while device.status().errors.get("mismatched_replies", 0) == 0:
        assert time.monotonic() < deadline, device.status()
        time.sleep(0.01)
    after = time.monotonic_ns()
    scan = device.wait_scan(5.0, newer_than_ns=after)  # the driver streams on
    assert scan is not None, device.status()
    assert len(scan.ranges) == len(scan.angles) == 1081
    errors = device.status().errors
    assert errors["mismatched_replies"] == 1
    assert errors["recoveries"] >= 1  # set up again, as after a broken scan
