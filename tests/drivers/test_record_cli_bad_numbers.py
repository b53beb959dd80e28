"""`sli-record` refuses bad numbers in one line with exit code 2 and leaves no file behind."""

from __future__ import annotations

import pytest
from refusals import parse_refused

from sli.drivers import record_cli


@pytest.mark.parametrize(
    "args",
    [
        ["--start-timeout", "inf"],  # was a traceback and a 267-byte file
        ["--start-timeout", "nan"],
        ["--start-timeout", "1e9"],
        ["--start-timeout", "0"],
        ["--duration", "nan"],
        ["--duration", "inf"],
        ["--duration", "-1"],
    ],
)
def test_a_bad_number_is_one_line_exit_2_and_no_file(tmp_path, capsys, args):
    out = tmp_path / "rec.mcap"
    port = str(tmp_path / "no-such-port")
    argv = ["--kobuki-port", port, "--devices", "kobuki", *args, str(out)]
    parse_refused(record_cli.main, argv, capsys, "sli-record", args[0])
    assert list(tmp_path.iterdir()) == []
