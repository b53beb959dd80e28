"""`sli-decode` on the real captures: the documented values come out as JSON lines."""

from __future__ import annotations

import json
import subprocess
import sys

from sli.drivers.hokuyo.emulator import MODELS, sample_md_scan_bytes
from sli.drivers.hokuyo.scip import encode_reply, parameter_line

DECODE = (sys.executable, "-m", "sli.drivers.decode_cli")


def decode(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*DECODE, *args], capture_output=True, text=True, timeout=60)


def test_real_kobuki_frame(real_data):
    result = decode("kobuki", str(real_data / "kobuki" / "feedback_real_1.bin"))
    assert result.returncode == 0, result.stderr
    (line,) = result.stdout.splitlines()
    basic = json.loads(line)["basic_sensor"]
    assert basic["timestamp_ms"] == 2984
    assert (basic["left_encoder"], basic["right_encoder"]) == (65532, 62447)
    assert basic["battery_v"] == 15.7
    counts = json.loads(result.stderr)
    assert counts["records"] == 1 and counts["errors"]["bad_checksum"] == 0


def test_real_urg04lx_reply(real_data):
    result = decode("scip", str(real_data / "hokuyo" / "urg04lx_gd_capture.scip"))
    assert result.returncode == 0, result.stderr
    (line,) = result.stdout.splitlines()
    reply = json.loads(line)
    assert reply["echo"] == "GD0044072501" and reply["status"] == "00"
    assert reply["steps"] == len(reply["ranges"]) == 682
    valid = [r for r in reply["ranges"] if r is not None]
    assert valid and all(0.02 <= r <= 5.6 for r in valid)  # metres, URG-04LX limits
    assert "no_return" not in reply  # no PP in the capture: no code table to read nulls by
    assert json.loads(result.stderr)["errors"]["checksum"] == 0


def test_garbage_is_counted_not_fatal(tmp_path, real_data):
    frame = (real_data / "kobuki" / "feedback_real_1.bin").read_bytes()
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


def test_utm_no_returns_are_listed_beside_the_null_ranges(tmp_path):
    pp = MODELS["UTM-30LX"].pp
    capture = tmp_path / "utm.scip"
    capture.write_bytes(
        encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in pp.items()])
        + sample_md_scan_bytes("UTM-30LX", seed=1)
    )
    result = decode("scip", str(capture))
    assert result.returncode == 0, result.stderr
    _, scan = (json.loads(line) for line in result.stdout.splitlines())
    no_return = scan["no_return"]
    assert 50 < len(no_return) < 200  # about 10 % of 1081 steps
    assert all(scan["ranges"][i] is None and scan["values"][i] == 1 for i in no_return)
    other_nulls = [i for i, r in enumerate(scan["ranges"]) if r is None and i not in no_return]
    assert other_nulls and all(scan["values"][i] != 1 for i in other_nulls)
