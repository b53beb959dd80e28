"""`sli-decode` reads its input in blocks: a capture far larger than memory (or a device node
that never ends) is decoded in bounded memory, and a reply split across blocks decodes whole."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sli.drivers import decode_cli
from sli.drivers.hokuyo.decode import decode_bytes
from sli.drivers.hokuyo.emulator import sample_md_scan_bytes

# Runs sli-decode and reports its own peak resident memory (kB) as the last line of stderr:
# VmHWM, which starts afresh with the new program, unlike ru_maxrss, which Linux keeps across
# exec and so would report the (large) test process that forked it.
PEAK_RSS = (
    "import re, sys\n"
    "from sli.drivers.decode_cli import main\n"
    "code = main(sys.argv[1:])\n"
    "status = open('/proc/self/status').read()\n"
    "print(re.search(r'VmHWM:\\s+(\\d+) kB', status).group(1), file=sys.stderr)\n"
    "sys.exit(code)\n"
)
CAPTURE_BYTES = 256 * 1024 * 1024


@pytest.mark.parametrize("protocol", ["kobuki", "scip"])
def test_a_huge_capture_is_decoded_in_bounded_memory(tmp_path, protocol):
    capture = tmp_path / "zeros.bin"
    with capture.open("wb") as f:
        f.truncate(CAPTURE_BYTES)  # sparse: reads as zeros, takes no disk
    result = subprocess.run(
        [sys.executable, "-c", PEAK_RSS, protocol, str(capture)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    counts_line, peak_line = result.stderr.strip().splitlines()
    assert json.loads(counts_line)["records"] == 0
    assert result.stdout == ""
    peak_mb = int(peak_line) / 1024
    assert peak_mb < 100, f"peak RSS {peak_mb:.0f} MB for a {CAPTURE_BYTES >> 20} MB capture"


def test_replies_split_across_blocks_decode_as_the_whole_capture(tmp_path, capsys):
    scan = sample_md_scan_bytes("UTM-30LX", seed=1)
    data = scan * (3 * decode_cli.READ_BYTES // len(scan) + 2)  # boundaries fall mid-reply
    capture = tmp_path / "scans.scip"
    capture.write_bytes(data)
    assert decode_cli.main(["scip", str(capture)]) == 0
    out, err = capsys.readouterr()
    records, errors = decode_bytes(data)
    assert [json.loads(line) for line in out.splitlines()] == records
    assert json.loads(err) == {"records": len(records), "errors": errors}
    assert len(records) == data.count(scan[:10]) > 3
