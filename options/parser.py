"""An argument parser whose errors are one line."""

from __future__ import annotations

import argparse
from typing import NoReturn

from sli.options.numbers import MAX_DURATION_S, real


class OneLineParser(argparse.ArgumentParser):
    """Errors are one line, `prog: error: message` as argparse words them, with exit code 2
    (argparse's own prints the usage first). Subparsers made from it are OneLineParsers too."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def add_duration_option(parser: argparse.ArgumentParser) -> None:
    """`--duration S`: stop after S seconds, for every command that runs until stopped."""
    parser.add_argument(
        "--duration",
        type=real(0, MAX_DURATION_S, above=True, unit="s"),
        metavar="S",
        help="stop after S seconds (at most a year)",
    )
