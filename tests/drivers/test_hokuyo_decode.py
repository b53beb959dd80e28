"""decode_bytes: raw SCIP captures → JSON-ready records and error counts."""

from __future__ import annotations

import json
import math

import numpy as np

from sli.drivers.hokuyo.decode import decode_bytes
from sli.drivers.hokuyo.emulator import MODELS
from sli.drivers.hokuyo.scip import (
    ScanRequest,
    encode_reply,
    parameter_line,
    scan_data_lines,
)


def test_real_capture(real_data):
    records, errors = decode_bytes((real_data / "hokuyo/urg04lx_gd_capture.scip").read_bytes())
    assert errors == {
        "checksum": 0,
        "malformed": 0,
        "truncated": 0,
        "unexpected": 0,
        "garbage_bytes": 0,
    }
    (record,) = records
    assert record["echo"] == "GD0044072501" and record["status_meaning"] == "ok"
    assert (record["timestamp_ms"], record["steps"], record["start_step"]) == (513, 682, 44)
    ranges, values = record["ranges"], record["values"]
    assert len(ranges) == 682 and ranges[:3] == [0.034, 0.034, 0.034]
    for r, v in zip(ranges, values, strict=True):
        assert (r is None) == (v < 20)  # error codes are null, never distances
        assert r is None or r == v / 1000
    assert json.loads(json.dumps(record)) == record
    assert "angle_min" not in record  # no PP in this capture
    assert "no_return" not in record  # so the model, and what its codes mean, is unknown


def test_pp_in_the_capture_gives_angles_and_limits():
    pp = MODELS["UTM-30LX"].pp
    request = ScanRequest("MD", 0, 1080, 1, 0, 0)
    values = np.full(1081, 1000)
    values[:3] = [1, 22, 60001]  # error code, below DMIN, beyond DMAX
    data = encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in pp.items()])
    data += encode_reply(request.command(), "99", scan_data_lines(42, values, 3))
    (pp_record, scan), errors = decode_bytes(data)
    assert pp_record["parameters"]["ARES"] == "1440"
    assert scan["ranges"][:4] == [None, None, None, 1.0]
    assert scan["no_return"] == [0]  # code 1 on a UTM-30LX: nothing within range
    assert math.isclose(scan["angle_min"], -0.75 * math.pi, abs_tol=1e-6)
    assert math.isclose(scan["angle_increment"], 2 * math.pi / 1440)
    assert (scan["range_min"], scan["range_max"]) == (0.023, 60.0)
    assert (scan["interval"], scan["remaining"]) == (0, 0)
    assert sum(errors.values()) == 0


def test_errors_are_counted_and_a_cut_off_end_is_truncated():
    good = encode_reply(b"QT", "00")
    bad = encode_reply(b"BM", "00").replace(b"00P", b"00Q")
    records, errors = decode_bytes(b"junk\n" + good + bad + good + b"MD0000")
    assert [r["command"] for r in records] == ["QT", "QT"]
    assert errors["checksum"] == 1 and errors["unexpected"] == 1
    assert errors["truncated"] == 1


def test_no_return_lists_only_the_utm30lx_code_1():
    values = np.array([1000, 1, 2, 3, 4, 5, 1, 30000])
    utm = MODELS["UTM-30LX"].pp
    request = ScanRequest("GD", 0, len(values) - 1, 1)
    data = encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in utm.items()])
    data += encode_reply(request.command(), "00", scan_data_lines(7, values, 3))
    (_, scan), _ = decode_bytes(data)
    assert scan["ranges"] == [1.0, None, None, None, None, None, None, 30.0]
    assert scan["no_return"] == [1, 6]

    urg = MODELS["URG-04LX"].pp  # its table has no "no object": every code is invalid
    request = ScanRequest("GD", 44, 44 + len(values) - 1, 1)
    data = encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in urg.items()])
    data += encode_reply(request.command(), "00", scan_data_lines(7, values % 5000, 3))
    (_, scan), _ = decode_bytes(data)
    assert scan["ranges"][1:7] == [None] * 6 and scan["no_return"] == []
