"""The shipped robot configuration is a valid `sli-runtime` command line."""

from __future__ import annotations

import shlex
from pathlib import Path

from locations import ROOT

from sli.runtime.cli import build_parser


def _env_value(path: Path, key: str) -> str:
    for line in path.read_text().splitlines():
        if line.startswith(f"{key}="):
            return shlex.split(line.partition("=")[2])[0]
    raise AssertionError(f"{key} not in {path}")


def test_service_arguments_parse():
    args = build_parser().parse_args(
        shlex.split(_env_value(ROOT / "systemd" / "sli-runtime.env", "SLI_ARGS"))
    )
    assert args.robot == "kobuki"
    assert (args.kobuki_port, args.hokuyo_port) == ("/dev/kobuki", "/dev/hokuyo")
    assert args.realtime
