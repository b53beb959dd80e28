"""`sli-runtime` checks that its output files can be written before the loop runs: a run must
not end with its report lost, or with a temporary file left behind."""

from __future__ import annotations

import subprocess
import sys

import pytest
from refusals import run_refused

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")
BASE = ("--robot", "sim", "--fast", "--no-telemetry", "--quiet", "--episodes", "1")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*RUNTIME, *BASE, *args], capture_output=True, text=True, timeout=120, check=False
    )


@pytest.mark.parametrize("option", ["--stats-json", "--record"])
@pytest.mark.parametrize("where", ["a folder", "in a missing folder"])
def test_an_output_that_cannot_be_written_is_refused_before_the_run(tmp_path, option, where):
    target = tmp_path if where == "a folder" else tmp_path / "nowhere" / "out"
    result = run(option, str(target))
    run_refused(result, "sli-runtime", option)
    assert list(tmp_path.iterdir()) == []  # no temporary file, no half recording
