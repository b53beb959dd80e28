"""The shipped robot configuration is a valid `sli-runtime` command line and file."""

from __future__ import annotations

import shlex
from pathlib import Path

from locations import ROOT

from sli.runtime.cli import parse_args


def _env_value(path: Path, key: str) -> str:
    for line in path.read_text().splitlines():
        if line.startswith(f"{key}="):
            return shlex.split(line.partition("=")[2])[0]
    raise AssertionError(f"{key} not in {path}")


def test_service_arguments_parse():
    argv = shlex.split(_env_value(ROOT / "systemd" / "sli-runtime.env", "SLI_ARGS"))
    assert argv == ["--config", "/etc/sli/robot.toml"]  # where install.sh puts robot.toml
    args = parse_args(["--config", str(ROOT / "systemd" / "robot.toml")])
    assert args.robot == "kobuki"
    assert (args.pedestrians, args.leg_classifier) == ("laser", "real")
    assert (args.kobuki_port, args.hokuyo_port) == ("/dev/kobuki", "/dev/hokuyo")
    assert args.realtime
