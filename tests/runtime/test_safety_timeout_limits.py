"""Safety timeouts have an upper bound: a stale reading never keeps the robot moving for long."""

from __future__ import annotations

import math

import pytest

from sli.runtime.safety import MAX_STALE_S, SafetyConfig


@pytest.mark.parametrize("field", ["scan_timeout_s", "odometry_timeout_s", "tracks_timeout_s"])
@pytest.mark.parametrize("value", [1e9, math.inf, math.nan, MAX_STALE_S * 1.01, 0.0, -0.1])
def test_a_timeout_beyond_the_maximum_or_not_positive_is_refused(field, value):
    with pytest.raises(ValueError, match=r"timeouts must be in \(0, 1\] s"):
        SafetyConfig(**{field: value})


def test_the_maximum_itself_is_accepted():
    config = SafetyConfig(scan_timeout_s=MAX_STALE_S, odometry_timeout_s=MAX_STALE_S)
    assert config.scan_timeout_s == MAX_STALE_S
