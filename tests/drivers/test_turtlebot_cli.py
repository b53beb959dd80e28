"""`sli-runtime --robot kobuki` refuses a robot it cannot start: one line, exit code 2."""

from __future__ import annotations

import subprocess
import sys

from e2e_emulated import settled_base_control
from zenoh_loopback import loopback_endpoint

from sli.drivers.kobuki.codec import BaseControl
from sli.drivers.kobuki.emulator import KobukiEmulator

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")


def run_kobuki(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*RUNTIME, "--robot", "kobuki", "--quiet", "--duration", "5",
         "--no-multicast", "--listen", loopback_endpoint(), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )  # fmt: skip


def assert_one_line_exit_2(result: subprocess.CompletedProcess, *fragments: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sli-runtime: "), result.stderr
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_missing_kobuki_port():
    result = run_kobuki("--kobuki-port", "/nonexistent")
    assert_one_line_exit_2(result, "cannot open Kobuki port /nonexistent")


def test_kobuki_with_unsupported_firmware(tmp_path):
    with KobukiEmulator(tmp_path / "kobuki", firmware=(2, 1, 0)) as base:
        result = run_kobuki("--kobuki-port", base.port, "--hokuyo-port", str(tmp_path / "h"))
    assert_one_line_exit_2(result, "firmware 2.1.0", "major version 1")


def test_laser_that_never_streams(tmp_path):
    missing = tmp_path / "hokuyo"
    with KobukiEmulator(tmp_path / "kobuki") as base:
        result = run_kobuki("--kobuki-port", base.port, "--hokuyo-port", str(missing))
        assert settled_base_control(base) == BaseControl(0, 0)
    assert_one_line_exit_2(result, f"Hokuyo on {missing}: no scan within 5 s", "cannot open")
