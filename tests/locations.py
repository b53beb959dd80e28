"""Where the tests find the project and its data, from any folder of the test tree."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
# Real recordings made by others (tests/data/README.md gives each file's source and licence).
REAL_DATA = DATA / "real"
