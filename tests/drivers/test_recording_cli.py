"""`sli-record` end to end: the real drivers against the emulators on ptys, in another process."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sli.drivers.hokuyo.emulator import HokuyoEmulator
from sli.drivers.kobuki.emulator import KobukiEmulator
from sli.drivers.recording_format import RecordingError
from sli.drivers.recording_reader import summarize
from sli.drivers.replay_robot import ReplayRobot

RECORD = (sys.executable, "-m", "sli.drivers.record_cli")
Y2020_NS = 1_577_836_800 * 10**9


def wait_for_scans(path: Path, count: int, timeout_s: float = 60.0) -> None:
    wait_for_messages(path, {"/scan": count}, timeout_s)


def wait_for_messages(path: Path, counts: dict[str, int], timeout_s: float = 60.0) -> None:
    """Until the flushed part of the recording holds `counts[topic]` messages of each topic (the
    file is readable while it is written); generous, as a loaded machine starts Python and the
    devices slowly."""
    deadline = time.monotonic() + timeout_s
    while not (path.exists() and _holds(path, counts)):
        assert time.monotonic() < deadline, f"{path} did not reach {counts}"
        time.sleep(0.05)


def _holds(path: Path, counts: dict[str, int]) -> bool:
    try:
        topics = summarize(path).topics
    except RecordingError:  # not even the header flushed yet
        return False
    return all(t in topics and topics[t].messages >= n for t, n in counts.items())


def replayed_scans(path: Path) -> int:
    robot = ReplayRobot(path)
    robot.start()
    t, seen, last = 0, 0, None
    while not robot.finished():
        robot.poll(t)
        scan = robot.scan()
        if scan is not None and scan is not last:
            seen, last = seen + 1, scan
        t += 5_000_000
    robot.close()
    return seen


@pytest.fixture
def devices():
    with KobukiEmulator() as kobuki, HokuyoEmulator("UTM-30LX") as hokuyo:
        yield kobuki, hokuyo


@pytest.fixture
def start_recording(devices):
    """Starts `sli-record` on both emulators; a recorder a failed test left running is killed,
    so that it does not hold the ptys for the next test."""
    started: list[subprocess.Popen] = []

    def start(out: Path, *extra: str) -> subprocess.Popen:
        kobuki, hokuyo = devices
        proc = subprocess.Popen(
            [*RECORD, "--kobuki-port", kobuki.port, "--hokuyo-port", hokuyo.port, *extra,
             str(out)],
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)


def test_sigterm_finishes_the_file(devices, start_recording, tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc = start_recording(out)
    wait_for_messages(out, {"/scan": 10, "/odom": 20})  # about half a second of streaming
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert err.startswith("sli-record: ") and "messages" in err
    summary = summarize(out)
    assert summary.finished and not summary.truncated
    assert summary.metadata["sli.recording"]["source"] == "sli-record"
    assert summary.metadata["sli.recording"]["format_version"] == "2"  # the ROS 2 profile
    assert summary.start_ns > Y2020_NS  # log times on the UNIX epoch
    topics = summary.topics
    for topic in ("/kobuki/raw/rx", "/kobuki/raw/tx", "/hokuyo/raw/rx", "/hokuyo/raw/tx"):
        assert (topics[topic].encoding, topics[topic].schema) == (
            "cdr", "std_msgs/msg/UInt8MultiArray"
        )  # fmt: skip
    assert topics["/scan"].schema == "sensor_msgs/msg/LaserScan"
    assert topics["/tf"].schema == "tf2_msgs/msg/TFMessage"
    assert topics["/odom"].messages >= 20 and topics["/scan"].messages >= 10
    assert replayed_scans(out) >= topics["/scan"].messages
    _, hokuyo = devices
    assert not hokuyo.streaming  # the driver stopped the laser (QT) on the way out


def test_sigkill_leaves_a_file_that_replays_up_to_the_cut(start_recording, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    proc = start_recording(out)
    wait_for_scans(out, 20)
    time.sleep(0.6)  # past one flush interval
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=10)
    summary = summarize(out)
    assert summary.truncated and not summary.finished
    assert summary.topics["/hokuyo/raw/rx"].messages > 20
    assert replayed_scans(out) >= 10


def test_duration_and_one_device(devices, tmp_path: Path) -> None:
    out = tmp_path / "laser.mcap"
    _, hokuyo = devices
    result = subprocess.run(
        [*RECORD, "--devices", "hokuyo", "--hokuyo-port", hokuyo.port, "--duration", "1", str(out)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 0, result.stderr
    topics = summarize(out).topics
    assert "/hokuyo/raw/rx" in topics and not any(t.startswith("/kobuki") for t in topics)
    # How many scans 1 s holds depends on the machine's load (the emulator is a thread here).
    assert "/odom" not in topics and topics["/scan"].messages > 0


@pytest.mark.parametrize(
    "args,message",
    [
        (["out.txt"], "must end in .mcap"),
        (["nodir/out.mcap"], "does not exist"),
        (["--devices", "kobuki,lidar", "x.mcap"], "--devices"),
        (["--duration", "0", "x.mcap"], "--duration"),
        (["--kobuki-port", "/dev/null-kobuki", "--devices", "kobuki", "x.mcap"], "Kobuki"),
        (["--hokuyo-port", "/nonexistent", "--devices", "hokuyo", "x.mcap"], "no scans"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_file(tmp_path: Path, args, message) -> None:
    result = subprocess.run(
        [*RECORD, "--start-timeout", "1", *args],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=tmp_path,
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sli-record: "), result.stderr
    assert message in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_an_existing_recording_is_kept(tmp_path: Path) -> None:
    old = tmp_path / "old.mcap"
    old.write_bytes(b"precious")
    result = subprocess.run([*RECORD, str(old)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "exists" in result.stderr
    assert old.read_bytes() == b"precious"
