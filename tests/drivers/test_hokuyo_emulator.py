"""The emulator as a device: SCIP 2.0 answers over a real pty, talked to with pyserial."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from sli.drivers.hokuyo.emulator import HokuyoEmulator, room_ranges
from sli.drivers.hokuyo.parser import Reply, ReplyParser


class Link:
    """pyserial on the emulator's port, one command at a time."""

    def __init__(self, port: str) -> None:
        self.serial = serial.Serial(port, 115200, timeout=0.02)
        self.parser = ReplyParser()

    def ask(self, command: bytes, wait_s: float = 0.15) -> list[Reply]:
        self.serial.write(command + b"\n")
        return self.listen(wait_s)

    def listen(self, wait_s: float) -> list[Reply]:
        out: list[Reply] = []
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            out += self.parser.feed(self.serial.read(self.serial.in_waiting or 1))
        return out


@pytest.fixture
def utm(tmp_path):
    with HokuyoEmulator("UTM-30LX", link=tmp_path / "utm") as emulator:
        link = Link(emulator.port)
        yield emulator, link
        link.serial.close()


def test_gd_needs_the_laser_and_returns_the_scripted_ranges(utm):
    emulator, link = utm
    (reply,) = link.ask(b"GD0000108001")
    assert reply.status == "10"  # laser off
    assert link.ask(b"BM")[0].status == "00"
    assert link.ask(b"BM")[0].status == "02"  # already on
    (scan,) = link.ask(b"GD0000108001")
    expected = room_ranges(emulator.geometry)(0)
    values = scan.values()
    valid = np.isfinite(expected)
    np.testing.assert_array_equal(values[valid], np.round(expected[valid] * 1000))
    assert set(values[np.isposinf(expected)].tolist()) == {1}  # UTM-30LX "no object" code
    assert set(values[np.isnan(expected)].tolist()) == {5}  # "other errors"
    (clustered,) = link.ask(b"GD0000108003")
    assert len(clustered.values()) == 361


def test_md_with_a_count_sends_that_many_scans_with_the_tag(utm):
    _, link = utm
    replies = link.ask(b"MD0000108001002;abc", wait_s=0.2)
    assert [(r.echo, r.status) for r in replies] == [
        (b"MD0000108001002;abc", "00"),
        (b"MD0000108001001;abc", "99"),
        (b"MD0000108001000;abc", "99"),
    ]
    assert replies[2].timestamp - replies[1].timestamp == 25  # 40 Hz
    assert link.listen(0.1) == []


def test_parameter_errors_and_time_mode_statuses(utm):
    _, link = utm
    assert link.ask(b"MD0000108101000")[0].status == "04"  # past AMAX
    assert link.ask(b"MD0500010001000")[0].status == "05"  # end before start
    assert link.ask(b"TM1")[0].status == "04"  # not in adjust mode
    assert link.ask(b"TM2")[0].status == "03"
    assert link.ask(b"TM0")[0].status == "00"
    assert link.ask(b"TM0")[0].status == "02"
    assert link.ask(b"QT")[0].status == "0E"  # nothing else is accepted in adjust mode
    assert link.ask(b"TM2")[0].status == "00"
    assert link.ask(b"SCIP2.0")[0].status == "0E"
    assert link.ask(b"XX") == []  # answered 0E, but not a command the parser knows
    assert link.ask(b"QT")[0].status == "00"


def test_urg04lx_boots_in_scip11(tmp_path):
    with HokuyoEmulator("URG-04LX", link=tmp_path / "urg") as emulator:
        link = Link(emulator.port)
        assert link.ask(b"VV")[0].status == "E"
        assert link.ask(b"SCIP2.0")[0].status == "0"
        (pp,) = link.ask(b"PP")
        assert pp.parameters["AMIN"] == "44" and pp.parameters["SCAN"] == "600"
        link.serial.close()


def test_ranges_come_from_the_callback(tmp_path):
    seen: list[int] = []

    def source(t_ns: int) -> np.ndarray:
        seen.append(t_ns)
        return np.full(1081, 1.5)

    with HokuyoEmulator("UTM-30LX", link=tmp_path / "cb", ranges=source) as emulator:
        link = Link(emulator.port)
        replies = link.ask(b"MD0540054001001", wait_s=0.1)
        assert replies[-1].values().tolist() == [1500]
        assert seen and abs(seen[-1] - emulator.scans[-1].step0_ns) == 0
        link.serial.close()


def test_cli_serves_until_sigterm(tmp_path):
    link_path = tmp_path / "hokuyo"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sli.drivers.hokuyo.emulator", "--link", str(link_path)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert f"on {link_path}" in line
        link = Link(str(link_path))
        assert link.ask(b"QT")[0].status == "00"
        link.serial.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
        assert not os.path.lexists(link_path)  # the device is gone with the emulator
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_cli_refuses_to_replace_a_real_file(tmp_path):
    target = tmp_path / "file"
    target.write_text("keep")
    result = subprocess.run(
        [sys.executable, "-m", "sli.drivers.hokuyo.emulator", "--link", str(target)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2 and "not a symlink" in result.stderr
    assert target.read_text() == "keep"
