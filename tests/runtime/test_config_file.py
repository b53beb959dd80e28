"""`sli-runtime --config FILE.toml`: the file, the command line over it, `--print-config`, and
every way a file can be refused (one line naming the key, exit 2)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from locations import ROOT
from mcap.reader import make_reader

from sli.runtime import cli, config


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_file_sets_options_and_the_command_line_overrides_it(tmp_path):
    path = write(
        tmp_path,
        '[runtime]\nrate = 30.0\n[safety]\nv_max = 0.4\n[kobuki]\ndevice_port = "/dev/ttyUSB7"\n'
        '[zenoh]\nlisten = ["tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001"]\nmulticast = false\n'
        "[laser_mount]\nx = 0.05\nyaw = 3.14159\n",
    )
    args = cli.parse_args(["--config", str(path)])
    assert (args.rate, args.safety_v_max, args.kobuki_port) == (30.0, 0.4, "/dev/ttyUSB7")
    assert args.listen == ["tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001"]
    assert args.no_multicast is True
    assert (args.laser_x, args.laser_y, args.laser_yaw) == (0.05, 0.0, 3.14159)
    args = cli.parse_args(["--config", str(path), "--rate", "20", "--listen", "tcp/127.0.0.1:9"])
    assert args.rate == 20.0
    assert args.listen == ["tcp/127.0.0.1:9"]  # a list given on the command line replaces
    assert args.safety_v_max == 0.4  # the rest of the file still holds


def test_the_laser_tracker_and_its_classifier_are_keys_of_the_file(tmp_path):
    path = write(tmp_path, '[navigation]\npedestrians = "laser"\nleg_classifier = "sim"\n')
    args = cli.parse_args(["--config", str(path)])
    assert (args.pedestrians, args.leg_classifier) == ("laser", "sim")


def test_print_config_is_a_file_that_reads_back_the_same(tmp_path, capsys):
    shipped = ROOT / "systemd" / "robot.toml"
    assert cli.main(["--config", str(shipped), "--print-config", "--seed", "7"]) == 0
    printed = capsys.readouterr().out
    assert 'device_port = "/dev/kobuki"' in printed
    assert "seed = 7" in printed
    # every key of the schema is in the output, set or not
    for key in config.KEYS:
        assert re.search(rf"^(# )?{key.name} = ", printed, re.MULTILINE), key.label
    again = write(tmp_path, printed)
    assert cli.main(["--config", str(again), "--print-config"]) == 0
    assert capsys.readouterr().out == printed


def test_every_flag_is_a_key_of_the_file():
    flags = {action.dest for action in cli.build_parser()._actions}
    assert flags - {key.dest for key in config.KEYS} == {"config", "print_config", "help"}


def test_the_documented_example_is_the_shipped_file():
    doc = (ROOT / "docs" / "robot-setup.md").read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.DOTALL)
    assert block is not None
    assert block.group(1) == (ROOT / "systemd" / "robot.toml").read_text()


@pytest.mark.parametrize(
    "text,message",
    [
        ("[runtime]\nrobots = 'sim'\n", "unknown key [runtime] robots"),
        ("[kobuki]\nport = '/dev/x'\n", "unknown key [kobuki] port"),
        ("[ros1]\nenabled = true\n", "unknown section [ros1]"),
        ("rate = 60.0\n", "top-level key rate: settings go in sections"),
        ("[runtime]\nrate = '60'\n", "[runtime] rate: must be a number, got '60'"),
        # a key of a flag is checked by the flag's own type: the file allows what it allows
        ("[runtime]\nrate = 0\n", "[runtime] rate: expected a number in (0, 1000] Hz"),
        ("[runtime]\nrate = 5000.0\n", "[runtime] rate: expected a number in (0, 1000] Hz"),
        ("[safety]\nscan_timeout = 5.0\n", "[safety] scan_timeout: expected a number in (0, 1] s"),
        ("[runtime]\nrecord = '/nonexistent/run.mcap'\n", "folder /nonexistent does not exist"),
        ("[zenoh]\nlisten = ['tcp/127.0.0.1:99999']\n", "[zenoh] listen: tcp/127.0.0.1:99999"),
        ("[ros2]\ndomain_id = 233\n", "[ros2] domain_id: expected an integer in [0, 232]"),
        ("[foxglove]\nport = 0\n", "[foxglove] port: expected an integer in [1, 65535]"),
        ("[runtime]\nrate = nan\n", "[runtime] rate: must be finite, got nan"),
        ("[runtime]\nrealtime = 1\n", "[runtime] realtime: must be true or false, got 1"),
        ("[runtime]\nrobot = 'roomba'\n", "[runtime] robot: must be one of sim, kobuki, replay"),
        ("[simulator]\nepisodes = 2.5\n", "[simulator] episodes: must be an integer, got 2.5"),
        ("[simulator]\nepisodes = true\n", "[simulator] episodes: must be an integer, got True"),
        ("[hokuyo]\ncluster = 0\n", "[hokuyo] cluster: must be in [1, 99], got 0"),
        ("[hokuyo]\nangle_min = -4.0\n", "[hokuyo] angle_min: must be in"),
        ("[laser_mount]\nx = 2.0\n", "[laser_mount] x: must be in [-1, 1], got 2.0"),
        ("[safety]\nv_max = 0.9\n", "[safety] v_max: must be in [0, 0.6], got 0.9"),
        ("[safety]\nscan_timeout = -1\n", "[safety] scan_timeout: expected a number in (0, 1]"),
        ("[zenoh]\nlisten = 'tcp/127.0.0.1:1'\n", "[zenoh] listen: must be a list of strings"),
        ("[telemetry]\nrobot_id = 'a/b'\n", "[telemetry] robot_id: robot id 'a/b'"),
        ("[runtime\nrate = 1\n", "config "),  # a TOML syntax error, with its position
    ],
)
def test_bad_file_is_one_line_naming_the_key_exit_2(tmp_path, capsys, text, message):
    path = write(tmp_path, text)
    assert cli.main(["--config", str(path), "--print-config"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "\n" not in err and captured.out == ""
    assert err.startswith(f"sli-runtime: config {path}: ")
    assert message in err


def test_values_the_file_allows_but_the_runtime_refuses_are_one_line(tmp_path):
    path = write(tmp_path, "[hokuyo]\nangle_min = 1.0\nangle_max = 0.5\n")
    result = subprocess.run(
        [sys.executable, "-m", "sli.runtime.cli", "--config", str(path), "--no-telemetry"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "sli-runtime: laser angle_min must be below angle_max, got 1 >= 0.5"
    )


def test_missing_file_exit_2(tmp_path, capsys):
    assert cli.main(["--config", str(tmp_path / "absent.toml")]) == 2
    assert "absent.toml: No such file or directory" in capsys.readouterr().err


def test_enabled_goals_show_in_status_line_and_events(tmp_path):
    """A configuration that lets the network move the robot says so, every second and as an
    event in the recording."""
    from zenoh_loopback import loopback_endpoint

    record = tmp_path / "run.mcap"
    path = write(
        tmp_path,
        f'[navigation]\naccept_goals = true\n[zenoh]\nlisten = ["{loopback_endpoint()}"]\n'
        f'multicast = false\n[runtime]\nrecord = "{record}"\nduration = 2.0\n'
        "[simulator]\nfast = true\n",
    )
    result = subprocess.run(
        [sys.executable, "-m", "sli.runtime.cli", "--config", str(path)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    status = [
        line for line in result.stdout.splitlines() if line.startswith("ticks ") and " | " in line
    ]
    assert status and all("inputs on: goals (zenoh sli/<id>/goal)" in s for s in status)
    with record.open("rb") as file:
        kinds = [
            message.data
            for _, channel, message in make_reader(file).iter_messages()
            if channel.topic == "/sli/events"
        ]
    assert any(b'"inputs_enabled"' in data and b"goals (zenoh" in data for data in kinds)
