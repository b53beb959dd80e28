"""SCIP 2.0 codec: documented vectors, the real URG-04LX capture, geometry from PP."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sli.drivers.hokuyo.emulator import MODELS, sample_md_scan_bytes
from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import ReplyParser, decode_scan_reply
from sli.drivers.hokuyo.scip import (
    ScanRequest,
    ScipError,
    checksum,
    decode_value,
    decode_values,
    encode_reply,
    encode_value,
    encode_values,
    join_block,
    line_checksum_ok,
    parameter_line,
    parse_parameter_line,
    scan_data_lines,
    split_block,
    status_meaning,
    with_checksum,
)

CAPTURE = "hokuyo/urg04lx_gd_capture.scip"


def test_documented_encoding_vectors():
    assert decode_value(b"CB") == 1234
    assert decode_value(b"1Dh") == 5432
    assert decode_value(b"m2@0") == 16000000
    assert encode_value(1234, 2) == b"CB"
    assert encode_value(5432, 3) == b"1Dh"
    assert encode_value(16000000, 4) == b"m2@0"


def test_documented_checksum_vectors():
    assert chr(checksum(b"00")) == "P"
    assert chr(checksum(b"99")) == "b"
    assert with_checksum(b"0E") == b"0Ee"
    assert line_checksum_ok(b"00P") and not line_checksum_ok(b"00Q")


def test_parameter_line_checksum_leaves_out_the_semicolon():
    line = parameter_line("DMIN", "23")
    assert line[:-1] == b"DMIN:23;"
    assert line[-1] == checksum(b"DMIN:23")
    assert line[-1] != checksum(b"DMIN:23;")
    assert parse_parameter_line(line) == ("DMIN", "23")
    assert parse_parameter_line(b"DMIN:23;" + bytes([checksum(b"DMIN:23;")])) is None


def test_values_round_trip_and_reject_bad_input():
    values = np.array([0, 1, 4095, 1234, 262143], dtype=np.int64)
    assert decode_values(encode_values(values, 3), 3).tolist() == values.tolist()
    assert decode_values(encode_values(values[:4], 2), 2).tolist() == values[:4].tolist()
    assert decode_values(encode_values(values, 4), 4).tolist() == values.tolist()
    with pytest.raises(ScipError):
        encode_values(np.array([4096]), 2)
    with pytest.raises(ScipError):
        decode_values(b"0000", 3)  # not a multiple of the width
    with pytest.raises(ScipError):
        decode_values(b"00\x7f", 3)  # outside 0x30..0x6F
    with pytest.raises(ScipError):
        decode_value(b"0 ")


def test_block_straddles_lines_and_checksums_are_checked_per_line():
    values = np.arange(100, 100 + 50)  # 150 characters: lines of 64, 64 and 22
    lines = split_block(encode_values(values, 3))
    assert [len(x) for x in lines] == [65, 65, 23]
    joined = join_block(lines)
    assert joined is not None and decode_values(joined, 3).tolist() == values.tolist()
    broken = [lines[0], lines[1][:10] + b"?" + lines[1][11:], lines[2]]
    assert join_block(broken) is None


def test_status_meanings_depend_on_the_command():
    assert status_meaning("BM", "02") == "laser is already on"
    assert status_meaning("MD", "02") == "end step has a non-numeric value"
    assert status_meaning("SCIP2.0", "0E") == "already in SCIP 2.0"
    assert status_meaning("QT", "0E") == "undefined command (2)"
    assert "hardware" in status_meaning("MD", "55")
    assert "stopped" in status_meaning("MD", "30")
    assert "SCIP 1.1" in status_meaning("QT", "E")


def test_scan_request_round_trips_through_its_command():
    md = ScanRequest("MD", 0, 1080, 1, 0, 0)
    assert md.command() == b"MD0000108001000"
    assert ScanRequest.from_echo(b"MD0000108001000;tag") == md
    assert md.n_values == 1081 and md.width == 3
    gd = ScanRequest.from_echo(b"GD0044072501")
    assert (gd.start, gd.end, gd.cluster, gd.n_values) == (44, 725, 1, 682)
    assert ScanRequest("GS", 0, 10, 3).n_values == 4  # clusters of 3 over 11 steps
    with pytest.raises(ScipError):
        ScanRequest.from_echo(b"MD00001080010")


def test_real_urg04lx_capture_decodes(real_data):
    raw = (real_data / CAPTURE).read_bytes()
    lines = raw.split(b"\n")
    assert lines[0] == b"GD0044072501"
    # Independent check of the file itself: every line after the echo carries a valid sum.
    body = [x for x in lines[1:] if x]
    assert len(body) == 34 and all(line_checksum_ok(x) for x in body)

    parser = ReplyParser()
    replies = parser.feed(raw)
    assert parser.error_total() == 0 and parser.errors["unexpected"] == 0
    assert len(replies) == 1
    reply = replies[0]
    assert (reply.command, reply.status) == ("GD", "00")
    assert reply.timestamp == decode_value(b"0081") == 513
    values = reply.values()
    assert len(values) == 682
    # The first values, decoded by hand from the first data line: "00R00R00R00T00W".
    assert values[:5].tolist() == [34, 34, 34, 36, 39]
    assert values.tolist() == [decode_value(reply.data[i : i + 3]) for i in range(0, 2046, 3)]

    pp = MODELS["URG-04LX"].pp
    geometry = ScanGeometry.from_pp(pp)
    ranges = geometry.ranges_m(values)
    invalid = np.isnan(ranges)
    assert np.array_equal(invalid, values < 20)  # URG-04LX error codes are 0..19
    assert 100 < invalid.sum() < 500
    valid = ranges[~invalid]
    assert valid.min() >= 0.02 and valid.max() <= 5.6
    assert 0.5 < float(np.median(valid)) < 5.0  # an indoor scene


def test_capture_decodes_the_same_in_any_chunking(real_data):
    raw = (real_data / CAPTURE).read_bytes()
    whole = ReplyParser().feed(raw)
    rng = np.random.default_rng(1)
    for line_end in (b"\n", b"\r", b"\r\n"):
        data = raw.replace(b"\n", line_end)
        parser = ReplyParser()
        cuts = np.sort(rng.integers(0, len(data), 40))
        out = []
        for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
            out += parser.feed(data[a:b])
        assert out == whole, line_end
        assert parser.error_total() == 0


def test_geometry_comes_from_pp_for_both_models():
    utm = ScanGeometry.from_pp(MODELS["UTM-30LX"].pp)
    urg = ScanGeometry.from_pp(MODELS["URG-04LX"].pp)
    assert (utm.n_steps, urg.n_steps) == (1081, 682)
    assert utm.scan_period_s == pytest.approx(0.025) and urg.scan_period_s == pytest.approx(0.1)
    assert utm.step_angle(540) == 0.0
    assert utm.step_angle(0) == pytest.approx(-0.75 * math.pi)
    assert utm.step_angle(1080) == pytest.approx(0.75 * math.pi)  # counter-clockwise = left
    angles = urg.angles(44, 682)
    assert angles[0] == pytest.approx((44 - 384) * 2 * math.pi / 1024, abs=1e-6)
    assert np.all(np.diff(angles) > 0)
    clustered = utm.angles(0, 361, 3)  # a cluster is reported at its centre step
    assert clustered[0] == pytest.approx(utm.step_angle(1), abs=1e-6)
    with pytest.raises(ScipError):
        ScanGeometry.from_pp({k: v for k, v in MODELS["UTM-30LX"].pp.items() if k != "ARES"})


def test_error_codes_are_never_distances():
    utm = ScanGeometry.from_pp(MODELS["UTM-30LX"].pp)
    ranges = utm.ranges_m(np.array([1, 2, 3, 4, 5, 22, 23, 1000, 60000, 60001]))
    assert ranges[0] == np.inf  # code 1: "no object in the range", free space
    assert np.isnan(ranges[1:6]).all()  # too near, interference, near-range, other, < DMIN
    assert ranges[6:9].tolist() == pytest.approx([0.023, 1.0, 60.0])
    assert np.isnan(ranges[9])  # beyond DMAX: not a distance the sensor vouches for
    assert ranges.dtype == np.float32


def test_the_urg04lx_has_no_no_return_code():
    urg = ScanGeometry.from_pp(MODELS["URG-04LX"].pp)
    assert urg.no_return_code is None
    ranges = urg.ranges_m(np.arange(0, 21))  # its codes are 0..19; 20 is DMIN
    assert np.isnan(ranges[:20]).all() and ranges[20] == pytest.approx(0.02)
    assert not np.isinf(ranges).any()


@pytest.mark.parametrize(
    ("modl", "code"),
    [
        ("UTM-30LX", 1),
        ("UTM-30LX-EW", 1),  # a variant reports the family's name first
        ("utm-30lx ", 1),
        ("URG-04LX(Hokuyo Automatic Co.,Ltd.)", None),
        ("UBG-04LX-F01", None),
        ("", None),  # no MODL: the code table is unknown, every code stays invalid
    ],
)
def test_the_code_table_follows_the_model_the_sensor_reports(modl, code):
    pp = {**MODELS["UTM-30LX"].pp, "MODL": modl}
    if not modl:
        del pp["MODL"]
    geometry = ScanGeometry.from_pp(pp)
    assert geometry.no_return_code == code
    assert (geometry.ranges_m(np.array([1]))[0] == np.inf) == (code == 1)


def test_a_code_at_or_above_dmin_is_a_distance():
    geometry = ScanGeometry.from_pp({**MODELS["UTM-30LX"].pp, "DMIN": "1"})
    assert geometry.no_return_code is None
    assert geometry.ranges_m(np.array([1]))[0] == pytest.approx(0.001)


def test_decode_scan_reply_on_a_full_utm_scan():
    raw = sample_md_scan_bytes("UTM-30LX", seed=3)
    geometry = ScanGeometry.from_pp(MODELS["UTM-30LX"].pp)
    stamp, ranges = decode_scan_reply(raw, geometry)
    assert ranges.shape == (1081,) and ranges.dtype == np.float32
    assert 0 <= stamp < 1 << 24
    assert 0.05 < np.isposinf(ranges).mean() < 0.15  # code 1
    assert 0.02 < np.isnan(ranges).mean() < 0.08  # code 5, "other errors"
    finite = ranges[np.isfinite(ranges)]
    assert finite.min() >= 0.023 and finite.max() <= 60.0
    with pytest.raises(ScipError):
        decode_scan_reply(raw[:-5], geometry)


def test_encode_reply_layout():
    reply = encode_reply(b"GD0000000201", "00", scan_data_lines(513, np.array([34, 5432, 2]), 3))
    assert (
        reply == b"GD0000000201\n00P\n00819\n00R1Dh002" + bytes([checksum(b"00R1Dh002")]) + b"\n\n"
    )
    assert encode_reply(b"QT", "E") == b"QT\nE\n\n"
