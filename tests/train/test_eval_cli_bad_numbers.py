"""`sli-eval` refuses bad numbers and outputs it cannot write in one line with exit code 2,
before the first episode runs."""

from __future__ import annotations

import pytest
from refusals import parse_refused

from sli.options.numbers import SEED_MAX
from sli.train import eval_cli


@pytest.mark.parametrize(
    "args",
    [
        ["--seed", "9" * 23],
        ["--seed", str(SEED_MAX + 1)],
        ["--seed", "-1"],
        ["--episodes", "9" * 23],
        ["--episodes", "-3"],
        ["--workers", "100000"],
        ["--render-episode", "-1"],
        ["--beep-threshold", "5"],  # no probability reaches it
        ["--beep-threshold", "nan"],
        ["--beep-hysteresis", "-0.1"],
        ["--beep-interval", "inf"],
        ["--beep-interval", "1e9"],
        ["--beep-duration", "inf"],
        ["--beep-duration", "1e9"],
    ],
)
def test_a_bad_number_is_refused_by_name(capsys, args):
    parser = eval_cli.build_parser()
    parse_refused(parser.parse_args, ["--episodes", "1", *args], capsys, "sli-eval", args[0])


@pytest.mark.parametrize("option", ["--json", "--plot"])
def test_an_output_that_is_a_folder_is_refused_before_the_first_episode(tmp_path, capsys, option):
    folder = tmp_path / "out.png"  # the right suffix, but a folder
    folder.mkdir()
    argv = ["--planner", "expert", "--episodes", "1", option, str(folder)]
    if option == "--plot":
        argv.append("--table")
    parse_refused(eval_cli.main, argv, capsys, "sli-eval", option, "is a directory")
    assert [p.name for p in tmp_path.iterdir()] == ["out.png"]
