"""The contract package: that every package takes its numbers from it."""

from __future__ import annotations

from sli import spec
from sli.spec import SPEC_V1


def test_the_observation_spec_carries_the_robot_constants():
    assert (SPEC_V1.v_min, SPEC_V1.v_max) == (spec.V_MIN, spec.V_MAX)
    assert (SPEC_V1.w_min, SPEC_V1.w_max) == (spec.W_MIN, spec.W_MAX)
    assert SPEC_V1.robot_radius == spec.ROBOT_RADIUS
