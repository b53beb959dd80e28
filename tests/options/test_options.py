"""Option types of `sli.options`: what they accept at their bounds and what they refuse."""

from __future__ import annotations

import argparse

import pytest

from sli.options.numbers import MAX_INTEGER_CHARS, integer, real
from sli.options.parser import OneLineParser
from sli.options.paths import writable_file


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e400", "0", "-1", "10.5", "x", ""])
def test_real_refuses_what_is_not_a_finite_number_in_range(text):
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected a number in \(0, 10\] Hz"):
        real(0, 10, above=True, unit="Hz")(text)


def test_real_takes_its_bounds():
    assert real(0, 10)("0") == 0.0
    assert real(0, 10, above=True)("10") == 10.0
    assert real(0, 10)("1e-300") == 1e-300


@pytest.mark.parametrize("text", ["-1", "11", "1.5", "nan", "1" * (MAX_INTEGER_CHARS + 1)])
def test_integer_refuses_what_is_not_an_integer_in_range(text):
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected an integer in \[0, 10\]"):
        integer(0, 10)(text)


def test_a_long_integer_is_refused_before_conversion():
    # int() itself refuses 5,000 digits with a long message about Python's digit limit.
    with pytest.raises(argparse.ArgumentTypeError) as caught:
        integer(0, 10)("9" * 5000)
    assert len(str(caught.value)) < 80


def test_errors_are_one_line_with_exit_2(capsys):
    parser = OneLineParser(prog="sli-x")
    parser.add_argument("--rate", type=real(0, 1000, above=True, unit="Hz"))
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--rate", "nan"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err == "sli-x: error: argument --rate: expected a number in (0, 1000] Hz, got 'nan'\n"


def test_subcommand_errors_are_one_line(capsys):
    parser = OneLineParser(prog="sli-x")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("init").add_argument("--seed", type=integer(0, 9))
    with pytest.raises(SystemExit):
        parser.parse_args(["init", "--seed", "-1"])
    assert capsys.readouterr().err.startswith("sli-x init: error: argument --seed: ")


def test_writable_file(tmp_path):
    assert writable_file(str(tmp_path / "out.json")) == tmp_path / "out.json"
    with pytest.raises(argparse.ArgumentTypeError, match="is a directory"):
        writable_file(str(tmp_path))
    with pytest.raises(argparse.ArgumentTypeError, match="does not exist"):
        writable_file(str(tmp_path / "nowhere" / "out.json"))
