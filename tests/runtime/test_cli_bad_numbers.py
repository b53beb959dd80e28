"""Bad numbers on the `sli-runtime` command line: one line on stderr and exit code 2 before
anything runs."""

from __future__ import annotations

import subprocess
import sys

import pytest
from refusals import parse_refused, run_refused

from sli.runtime import cli

RUNTIME = (sys.executable, "-m", "sli.runtime.cli")
BASE = ["--robot", "sim", "--fast", "--no-telemetry", "--quiet", "--episodes", "1"]


@pytest.mark.parametrize(
    "args",
    [
        ["--rate", "nan"],
        ["--rate", "inf"],
        ["--rate", "1e6"],
        ["--duration", "nan"],
        ["--duration", "-1"],
        ["--duration", "inf"],
        ["--episodes", "-3"],
        ["--episodes", "9" * 23],
        ["--seed", "-1"],
        ["--seed", "9" * 23],
        ["--max-goal-distance", "-5"],
        ["--max-goal-distance", "nan"],
        ["--beep-threshold", "5"],
        ["--beep-hysteresis", "nan"],
        ["--beep-interval", "inf"],
        ["--beep-interval", "1e9"],
        ["--scan-timeout", "1e9"],
        ["--odom-timeout", "1e9"],
        ["--tracks-timeout", "inf"],
        ["--scan-timeout", "0"],
        ["--odom-timeout", "1.5"],
        ["--cpu", "-1"],
        ["--cpu", "9" * 23],
    ],
)
def test_a_bad_number_is_refused_by_name(capsys, args):
    parse_refused(cli.build_parser().parse_args, BASE + args, capsys, "sli-runtime", args[0])


@pytest.mark.parametrize(
    "args", [["--rate", "nan"], ["--duration", "nan"], ["--beep-interval", "inf"]]
)
def test_the_command_refuses_before_it_runs(args):
    # These gave a traceback, or (--duration nan) a run that never ended.
    result = subprocess.run(
        [*RUNTIME, *BASE, *args], capture_output=True, text=True, timeout=60, check=False
    )
    run_refused(result, "sli-runtime", args[0])
    assert result.stdout == ""
