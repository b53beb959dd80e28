"""`sli-train` refuses bad numbers in one line with exit code 2, before any work."""

from __future__ import annotations

import pytest
from refusals import parse_refused

from sli.options.numbers import SEED_MAX
from sli.train import cli


@pytest.mark.parametrize("seed", ["-1", "1" * 23, str(SEED_MAX + 1), "nan"])
def test_init_refuses_a_seed_out_of_range(tmp_path, capsys, seed):
    # 23 digits was a traceback, -1 was accepted
    out = tmp_path / "ckpt.pt"
    parse_refused(cli.main, ["init", "--seed", seed, "-o", str(out)], capsys, "sli-train init")
    assert not out.exists()


def test_init_takes_the_largest_seed(tmp_path, capsys):
    out = tmp_path / "ckpt.pt"
    assert cli.main(["init", "--seed", str(SEED_MAX), "-o", str(out)]) == 0
    assert out.stat().st_size > 0


@pytest.mark.parametrize(
    "args",
    [
        ["all", "--out", "run", "--seed", "9" * 23],
        ["all", "--out", "run", "--workers", "0"],
        ["all", "--out", "run", "--workers", "100000"],
        ["all", "--out", "run", "--ppo-iterations", "-1"],
        ["all", "--out", "run", "--ppo-silent-every", "-1"],
        ["all", "--out", "run", "--ppo-expert-coef", "-0.5"],
        ["all", "--out", "run", "--ppo-expert-coef", "nan"],
        ["all", "--out", "run", "--dagger-rounds", "7"],
        ["all", "--out", "run", "--sli-dagger-rounds", "11"],
        ["all", "--out", "run", "--oracle-wait-steps", "0"],
        ["all", "--out", "run", "--sl-samples", "99"],
        ["all", "--out", "run", "--oracle-wait-steps", "25"],
        ["all", "--out", "run", "--collect-episodes", "0"],
        ["label", "render", "labels.npz", "--out", "review", "--count", "0"],
        ["label", "render", "labels.npz", "--out", "review", "--start", "9" * 23],
        ["legs", "--seed", "-1"],
        ["legs", "--iterations", "0"],
        ["legs", "--output", "/nonexistent/legs.onnx"],
        ["legs", "--domain", "both"],
    ],
)
def test_commands_refuse_a_bad_number_by_name(capsys, args):
    prog = " ".join(
        ["sli-train", *(a for a in args[:2] if a in ("all", "label", "render", "legs"))]
    )
    parse_refused(cli.build_parser().parse_args, args, capsys, prog, args[-2])
