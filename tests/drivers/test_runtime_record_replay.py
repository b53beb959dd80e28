"""`sli-runtime --record` writes a replayable file; `--robot replay` runs the loop on one."""

from __future__ import annotations

import json
import subprocess
import sys

from locations import DATA

from sli.drivers.recording_reader import summarize

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*RUNTIME, "--no-telemetry", "--quiet", *args],
        capture_output=True, text=True, timeout=180, check=False,
    )  # fmt: skip


def test_record_then_replay_the_recording(tmp_path):
    recording = tmp_path / "run.mcap"
    result = run("--robot", "sim", "--fast", "--duration", "3", "--record", str(recording))
    assert result.returncode == 0, result.stderr
    summary = summarize(recording)
    assert summary.finished and not summary.truncated
    topics = summary.topics
    assert topics["/sli/state"].messages >= 3 * 30 - 2  # decimated to 30 Hz
    assert topics["/scan"].schema == "sensor_msgs/msg/LaserScan" and topics["/scan"].messages > 50
    events = [t for name, t in topics.items() if name == "/sli/events"]
    assert events and events[0].messages >= 1  # episode_started at least

    # the simulator's recording holds decoded readings only: replay drives the loop with them
    stats = tmp_path / "stats.json"
    result = run("--robot", "replay", "--replay", str(recording), "--fast", "--goal", "1,0",
                 "--stats-json", str(stats))  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = json.loads(stats.read_text())
    assert 100 < report["ticks"] < 3 * 60 + 30  # ran the recording's length, then ended
    assert report["torch_imported"] is False


def test_replay_of_recorded_device_bytes_runs_the_codecs(tmp_path):
    stats = tmp_path / "stats.json"
    result = run("--robot", "replay", "--replay", str(DATA / "emulated_turtlebot.mcap"),
                 "--fast", "--goal", "2,0", "--stats-json", str(stats))  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = json.loads(stats.read_text())
    assert report["ticks"] > 60
    # scans and odometry came out of the recorded bytes: not stopped for stale data throughout
    assert report["stop_reasons"].get("scan_stale", 0) < report["ticks"]
    assert report["stop_reasons"].get("odometry_stale", 0) < report["ticks"]


def test_record_never_overwrites(tmp_path):
    existing = tmp_path / "run.mcap"
    existing.write_bytes(b"precious")
    result = run("--robot", "sim", "--fast", "--duration", "1", "--record", str(existing))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert existing.read_bytes() == b"precious"


def test_replay_needs_a_recording(tmp_path):
    result = run("--robot", "replay", "--fast")
    assert result.returncode == 2 and "--replay" in result.stderr
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"not mcap")
    result = run("--robot", "replay", "--replay", str(bogus), "--fast")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
