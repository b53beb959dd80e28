"""`sli-decode` on the real captures: the documented values come out as JSON lines."""

from __future__ import annotations

import json
import subprocess
import sys

DECODE = (sys.executable, "-m", "sli.drivers.decode_cli")


def decode(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*DECODE, *args], capture_output=True, text=True, timeout=60)


def test_real_kobuki_frame(shared_data):
    result = decode("kobuki", str(shared_data / "kobuki" / "feedback_real_1.bin"))
    assert result.returncode == 0, result.stderr
    (line,) = result.stdout.splitlines()
    basic = json.loads(line)["basic_sensor"]
    assert basic["timestamp_ms"] == 2984
    assert (basic["left_encoder"], basic["right_encoder"]) == (65532, 62447)
    assert basic["battery_v"] == 15.7
    counts = json.loads(result.stderr)
    assert counts["records"] == 1 and counts["errors"]["bad_checksum"] == 0


def test_real_urg04lx_reply(shared_data):
    result = decode("scip", str(shared_data / "hokuyo" / "urg04lx_gd_capture.scip"))
    assert result.returncode == 0, result.stderr
    (line,) = result.stdout.splitlines()
    reply = json.loads(line)
    assert reply["echo"] == "GD0044072501" and reply["status"] == "00"
    assert reply["steps"] == len(reply["ranges"]) == 682
    valid = [r for r in reply["ranges"] if r is not None]
    assert valid and all(0.02 <= r <= 5.6 for r in valid)  # metres, URG-04LX limits
    assert json.loads(result.stderr)["errors"]["checksum"] == 0


def test_garbage_is_counted_not_fatal(tmp_path, shared_data):
    frame = (shared_data / "kobuki" / "feedback_real_1.bin").read_bytes()
    capture = tmp_path / "capture.bin"
    capture.write_bytes(b"\x00\xaa\x13garbage" + frame + frame[:40])
    result = decode("kobuki", str(capture))
    assert result.returncode == 0
    assert len(result.stdout.splitlines()) == 1
    errors = json.loads(result.stderr)["errors"]
    assert errors["garbage_bytes"] > 0


def test_missing_file_is_one_line_exit_2(tmp_path):
    result = decode("scip", str(tmp_path / "missing.scip"))
    assert result.returncode == 2
    assert result.stderr.strip().startswith("sli-decode: cannot read")
    assert len(result.stderr.strip().splitlines()) == 1
