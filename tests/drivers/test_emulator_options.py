"""The emulators' command lines refuse bad numbers in one line with exit code 2."""

from __future__ import annotations

import pytest
from refusals import parse_refused

from sli.drivers import emulated
from sli.drivers.hokuyo import emulator as hokuyo_emulator
from sli.drivers.kobuki import emulator as kobuki_emulator

CASES = [
    (emulated, "python -m sli.drivers.emulated", ["--duration", "inf"]),
    (emulated, "python -m sli.drivers.emulated", ["--status", "nan"]),
    (emulated, "python -m sli.drivers.emulated", ["--seed", "9" * 23]),
    (kobuki_emulator, "python -m sli.drivers.kobuki.emulator", ["--duration", "inf"]),
    (kobuki_emulator, "python -m sli.drivers.kobuki.emulator", ["--duration", "-1"]),
    (hokuyo_emulator, "python -m sli.drivers.hokuyo.emulator", ["--start-time-ms", "-1"]),
    (hokuyo_emulator, "python -m sli.drivers.hokuyo.emulator", ["--start-time-ms", "9" * 23]),
]


@pytest.mark.parametrize(("module", "prog", "args"), CASES)
def test_a_bad_number_is_refused_by_name(capsys, module, prog, args):
    parse_refused(module.main, args, capsys, prog, args[0])
