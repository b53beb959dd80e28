"""Numeric option types, e.g. `add_argument("--rate", type=real(0, 1000, above=True))`: the
value is finite and within the range, else argparse names the option in its one-line error."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

SEED_MAX = 2**32 - 1  # within the range of every seeding API the project calls
MAX_DURATION_S = 365 * 24 * 3600.0  # a run or a recording of up to a year
# An integer option longer than this is refused before conversion: Python refuses to convert
# more than 4300 digits with a traceback, and no option needs more than a few.
MAX_INTEGER_CHARS = 20


def _shown(text: str) -> str:
    return repr(text if len(text) <= 24 else f"{text[:21]}...")


def _bound(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


def real(low: float, high: float, *, above: bool = False, unit: str = "") -> Callable[[str], float]:
    """A float in [low, high] (`above`: in (low, high]); NaN and infinities are refused."""
    bounds = f"{_bound(low)}, {_bound(high)}"
    interval = f"{'(' if above else '['}{bounds}]{f' {unit}' if unit else ''}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        in_range = (value > low if above else value >= low) and value <= high
        if not (math.isfinite(value) and in_range):
            raise argparse.ArgumentTypeError(f"expected a number in {interval}, got {_shown(text)}")
        return value

    parse.__name__ = "number"  # argparse names the type in its own messages
    return parse


def integer(low: int, high: int) -> Callable[[str], int]:
    """An integer in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text) if len(text.strip()) <= MAX_INTEGER_CHARS else None
        except ValueError:
            value = None
        if value is None or not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"expected an integer in [{low}, {high}], got {_shown(text)}"
            )
        return value

    parse.__name__ = "integer"
    return parse
