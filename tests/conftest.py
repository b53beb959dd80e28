"""Shared fixtures: where the real recordings live."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    """`../shared/data` beside the project root, or $SLI_SHARED_DATA. Tests that need the real
    recordings fail (not skip) when they are missing: they are part of the test suite."""
    return Path(os.environ.get("SLI_SHARED_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_dir()
    if not path.is_dir():
        pytest.fail(f"real recordings not found at {path} (set SLI_SHARED_DATA)")
    return path
