"""benchmarks/perception.py --against: a revision git does not know is one line and exit 2."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_an_unknown_revision_is_one_line_and_exit_2():
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks/perception.py"), "--against", "no-such-rev",
         "--scans", "1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert lines == [
        "benchmarks/perception.py: --against no-such-rev: not a revision with perception/"
    ]
