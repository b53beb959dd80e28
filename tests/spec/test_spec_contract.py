"""The contract package: its motion helpers, and that every package takes its numbers from it."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sli import spec
from sli.runtime.arbiter import BeepArbiter
from sli.runtime.cli import build_parser
from sli.runtime.goal import Goal, goal_reached
from sli.runtime.safety import SafetyConfig
from sli.sim.params import SimParams
from sli.spec import SPEC_V1, ramp, wrap_angle
from sli.train.sl import SLConfig

finite = st.floats(-1e6, 1e6, allow_nan=False)
inside = st.floats(-math.pi, math.pi, exclude_max=True)


@given(inside)
def test_an_angle_inside_the_range_comes_back_unchanged(a):
    assert wrap_angle(a) == a


@given(finite)
def test_wrap_angle_lands_in_range_on_the_same_direction(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_wrap_angle_edges():
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_ramp_limits_growth_by_up_and_everything_else_by_down():
    up, down, dt = 0.5, 2.0, 0.1
    assert ramp(0.2, 1.0, up, down, dt) == pytest.approx(0.25)  # speeding up
    assert ramp(-0.2, -1.0, up, down, dt) == pytest.approx(-0.25)  # speeding up backwards
    assert ramp(0.8, 0.0, up, down, dt) == pytest.approx(0.6)  # slowing down
    assert ramp(0.1, -1.0, up, down, dt) == pytest.approx(-0.1)  # reversing through zero
    assert ramp(0.0, 1.0, up, down, dt) == pytest.approx(0.05)  # from standstill: growth
    assert ramp(0.3, 0.32, up, down, dt) == 0.32  # within one step: reached exactly
    assert ramp(0.3, 1.0, up, down, 0.0) == 0.3  # no time, no change


@given(finite, finite, st.floats(0.01, 10), st.floats(0.01, 10), st.floats(0, 1))
def test_ramp_moves_towards_the_target_by_at_most_the_larger_limit(current, target, up, down, dt):
    nxt = ramp(current, target, up, down, dt)
    rounding = 1e-12 * (abs(current) + abs(target))  # current + (target - current) may round
    assert min(current, target) - rounding <= nxt <= max(current, target) + rounding
    assert abs(nxt - current) <= max(up, down) * dt * (1 + 1e-12) + 1e-9


def test_the_observation_spec_carries_the_robot_constants():
    assert (SPEC_V1.v_min, SPEC_V1.v_max) == (spec.V_MIN, spec.V_MAX)
    assert (SPEC_V1.w_min, SPEC_V1.w_max) == (spec.W_MIN, spec.W_MAX)
    assert SPEC_V1.robot_radius == spec.ROBOT_RADIUS


def test_simulator_and_safety_supervisor_share_the_robot_limits():
    sim, safety = SimParams(), SafetyConfig()
    assert (sim.v_min, sim.v_max, sim.w_max) == (safety.v_min, safety.v_max, safety.w_max)
    assert -sim.w_max == safety.w_min
    assert (sim.accel_v, sim.decel_v, sim.accel_w, sim.decel_w) == (
        safety.v_accel,
        safety.v_decel,
        safety.w_accel,
        safety.w_decel,
    )
    assert sim.robot_radius == SPEC_V1.robot_radius


def test_the_robot_stops_where_the_simulator_scores_a_success():
    tolerance = SimParams().goal_tolerance
    assert goal_reached(Goal(0.0, 0.0), (tolerance - 1e-9, 0.0, 0.0))
    assert not goal_reached(Goal(0.0, 0.0), (tolerance + 1e-9, 0.0, 0.0))


def test_training_evaluation_and_robot_beep_at_one_threshold():
    args = build_parser().parse_args([])
    arbiter = BeepArbiter()
    assert args.beep_threshold == arbiter.threshold == SLConfig().threshold == spec.BEEP_THRESHOLD
    assert args.beep_hysteresis == arbiter.hysteresis == spec.BEEP_HYSTERESIS
    assert args.beep_interval == spec.BEEP_INTERVAL_S
    assert arbiter.min_interval_ns == round(spec.BEEP_INTERVAL_S * 1e9)
    # The interval is shorter than a beep: a sustained request beeps without gaps.
    assert spec.BEEP_INTERVAL_S < spec.BEEP_DURATION_S
