"""An argument parser whose errors are one line."""

from __future__ import annotations

import argparse
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """Errors are one line, `prog: error: message` as argparse words them, with exit code 2
    (argparse's own prints the usage first). Subparsers made from it are OneLineParsers too."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")
