"""sli-export refuses checkpoints whose content is wrong (keys, shapes, values, spec) through the
CLI: exit code 2, one line on stderr, no traceback, no output file."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from test_export_cli import check_refusal, mutated

CASES: dict[str, tuple[Callable[[Path], None], str]] = {
    "missing keys": (mutated(lambda d: d.pop("interaction")), "missing keys: interaction"),
    "shape mismatch": (
        mutated(lambda d: d["planning"]["state_dict"].update({"fc2.weight": torch.zeros(3, 3)})),
        "planning.fc2.weight has shape [3, 3]",
    ),
    "NaN weights": (
        mutated(lambda d: d["planning"]["state_dict"]["fc1.bias"].fill_(float("nan"))),
        "NaN/Inf",
    ),
    "Inf weights": (
        mutated(lambda d: d["interaction"]["state_dict"]["fc.weight"].fill_(float("inf"))),
        "NaN/Inf",
    ),
    "unknown spec": (mutated(lambda d: d["obs_spec"].update(version="v2")), "unknown obs spec"),
}


@pytest.mark.parametrize("case", CASES)
def test_checkpoints_with_bad_content_are_refused(tmp_path, case):
    check_refusal(tmp_path, *CASES[case])
