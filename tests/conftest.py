"""Shared fixtures: the real recordings in tests/data/real/."""

from __future__ import annotations

from pathlib import Path

import pytest
from locations import REAL_DATA


@pytest.fixture(scope="session")
def real_data() -> Path:
    """The folder of real recordings that the repository carries (tests/data/README.md)."""
    return REAL_DATA
