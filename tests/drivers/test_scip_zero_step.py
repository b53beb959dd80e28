"""A scan reply whose echo names no steps (end step before start step) is a decode error."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from sli.drivers.hokuyo.decode import decode_bytes
from sli.drivers.hokuyo.emulator import MODELS
from sli.drivers.hokuyo.parser import ReplyParser
from sli.drivers.hokuyo.scip import encode_reply, parameter_line, scan_data_lines

PP = encode_reply(b"PP", "00", [parameter_line(k, v) for k, v in MODELS["UTM-30LX"].pp.items()])
# GD from step 100 to step 50: no step at all, and no data line after the timestamp.
INVERTED_GD = encode_reply(b"GD0100005001", "00", scan_data_lines(7, np.zeros(0, int), 3))
GOOD_GD = encode_reply(b"GD0000000201", "00", scan_data_lines(8, np.array([500, 600, 700]), 3))


def test_the_parser_rejects_an_inverted_range_and_keeps_the_next_reply():
    parser = ReplyParser()
    replies = parser.feed(PP + INVERTED_GD + GOOD_GD)
    assert [r.echo for r in replies] == [b"PP", b"GD0000000201"]
    assert parser.errors["malformed"] == 1


def test_decode_bytes_counts_it_instead_of_raising():
    records, errors = decode_bytes(PP + INVERTED_GD + GOOD_GD)
    assert [r["command"] for r in records] == ["PP", "GD"]
    assert records[1]["ranges"] == [0.5, 0.6, 0.7]
    assert errors["malformed"] == 1


def test_sli_decode_scip_exits_0_on_it(tmp_path):
    capture = tmp_path / "zero_step.scip"
    capture.write_bytes(PP + INVERTED_GD)
    result = subprocess.run(
        [sys.executable, "-m", "sli.drivers.decode_cli", "scip", str(capture)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert [json.loads(line)["command"] for line in result.stdout.splitlines()] == ["PP"]
    assert json.loads(result.stderr)["errors"]["malformed"] == 1
