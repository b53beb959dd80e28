"""BeepArbiter: hysteresis on the model's probability, the minimum interval, the rule modes."""

import math

import numpy as np
import pytest

from sli.runtime.arbiter import BeepArbiter
from sli.runtime.interaction import parse_interaction

S = 1_000_000_000
TICK = S // 60
IN_REACH = np.array([[0.5, 0.0]])  # a pedestrian within SLI's reach, relative to the robot


def test_threshold_and_hysteresis():
    arb = BeepArbiter(threshold=0.5, hysteresis=0.1, min_interval_s=0.0)
    assert not arb.update(0, 0.49, IN_REACH) and not arb.active
    assert arb.update(1, 0.5, IN_REACH) and arb.active
    assert arb.update(2, 0.41, IN_REACH)  # still on inside the hysteresis band
    assert arb.update(3, 0.4, IN_REACH)  # 0.4 is not below 0.5 − 0.1
    assert not arb.update(4, 0.39, IN_REACH) and not arb.active
    assert not arb.update(5, 0.45, IN_REACH)  # off stays off inside the band
    assert arb.update(6, 0.7, IN_REACH)


def test_sustained_request_repeats_at_the_minimum_interval():
    arb = BeepArbiter(min_interval_s=1.0)
    tick = S // 50  # exactly 20 ms
    starts = [i for i in range(3 * 50) if arb.update(i * tick, 0.9, IN_REACH)]
    assert starts == [0, 50, 100]
    assert arb.beeps == 3
    # at 60 Hz, 60 ticks of S // 60 ns are 40 ns short of a second: one more tick to wait
    arb = BeepArbiter(min_interval_s=1.0)
    assert [i for i in range(125) if arb.update(i * TICK, 0.9, IN_REACH)] == [0, 61, 122]


def test_chattering_probability_never_beeps_closer_than_the_interval():
    arb = BeepArbiter(hysteresis=0.0, min_interval_s=1.0)
    probs = np.tile([0.9, 0.1], 90)  # on, off, on, off... for 3 s at 60 Hz
    starts = [i * TICK for i, p in enumerate(probs) if arb.update(i * TICK, float(p), IN_REACH)]
    assert len(starts) == 3 and np.all(np.diff(starts) >= S)


def test_non_finite_probability_is_no_beep():
    arb = BeepArbiter(min_interval_s=0.0)
    assert arb.update(0, 0.9, IN_REACH)
    assert not arb.update(1, math.nan, IN_REACH) and not arb.active
    assert not arb.update(2, math.inf, IN_REACH)


def test_fd_rule_mode():
    arb = BeepArbiter(interaction=parse_interaction("fd:1.0"), min_interval_s=1.0)
    near = np.array([[0.8, 0.3], [4.0, 0.0]])
    assert not arb.update(0, 0.99, np.array([[1.5, 0.0]]))  # the probability is ignored
    assert arb.update(TICK, 0.0, near)
    assert not arb.update(2 * TICK, 0.0, near) and arb.active  # rate-limited
    assert arb.update(TICK + S, 0.0, near)
    assert not arb.update(3 * S, 0.0, None) and not arb.active  # no tracks


def test_plain_sli_is_the_model_alone():
    arb = BeepArbiter(min_interval_s=0.0)  # the default: SLI with no reach rule
    assert arb.update(0, 0.9, None)  # no tracks: the model's request is enough


def test_sli_with_a_reach_beeps_only_while_a_pedestrian_is_within_it():
    arb = BeepArbiter(min_interval_s=0.0, interaction=parse_interaction("sli:1.0"))
    assert not arb.update(0, 0.9, None) and not arb.active  # no tracks
    assert not arb.update(1, 0.9, np.array([[1.01, 0.0], [0.0, -2.0]]))
    assert arb.update(2, 0.9, np.array([[0.0, 0.99]]))
    # The request stays on outside the reach: the beep resumes without a new threshold crossing.
    assert not arb.update(3, 0.45, np.array([[0.0, 1.2]])) and not arb.active
    assert arb.update(4, 0.45, np.array([[0.0, 0.7]]))
    wide = BeepArbiter(min_interval_s=0.0, interaction=parse_interaction("sli:1.5"))
    assert wide.update(0, 0.9, np.array([[1.2, 0.0]]))


def test_fdv_rule_mode_needs_velocities_towards_the_robot():
    arb = BeepArbiter(interaction=parse_interaction("fdv:1.0,0.3"), min_interval_s=0.0)
    rel = np.array([[0.8, 0.0]])
    assert not arb.update(0, 0.0, rel, None)  # standing still
    assert not arb.update(1, 0.0, rel, np.array([[0.6, 0.0]]))  # walking away
    assert arb.update(2, 0.0, rel, np.array([[-0.6, 0.0]]))


def test_none_never_beeps():
    arb = BeepArbiter(interaction=parse_interaction("none"))
    assert not arb.update(0, 1.0, np.zeros((1, 2)))
    assert arb.beeps == 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"hysteresis": -0.1},
        {"threshold": 0.05, "hysteresis": 0.1},
        {"min_interval_s": -1},
        {"threshold": 5.0},  # no probability reaches it: the robot would never beep
        {"threshold": math.nan},
        {"min_interval_s": math.inf},  # was an OverflowError when converted to nanoseconds
        {"min_interval_s": 61.0},
    ],
)
def test_invalid_settings(kwargs):
    with pytest.raises(ValueError):
        BeepArbiter(**kwargs)


def test_a_sustained_request_with_the_runtime_defaults_beeps_without_gaps():
    # The policy was trained to beep during every control step it asks to; the simulated robot's
    # beeps (SimRobot's default length) started at the runtime's default interval must leave no
    # silent moment while the request lasts.
    from sli.drivers.sim_robot import SimRobot
    from sli.runtime.cli import build_parser

    interval = build_parser().parse_args(["--robot", "sim"]).beep_interval
    arb = BeepArbiter(min_interval_s=interval)
    length_ns = round(SimRobot().beep_duration * S)
    starts = [i * TICK for i in range(5 * 60) if arb.update(i * TICK, 0.9, IN_REACH)]
    covered_until = 0
    for start in starts:
        assert start <= covered_until, f"silent from {covered_until / S:.2f} s to {start / S:.2f} s"
        covered_until = start + length_ns
    assert covered_until >= 5 * S - TICK


def test_nan_interval_is_refused_by_name():
    with pytest.raises(ValueError, match="min_interval_s"):
        BeepArbiter(min_interval_s=math.nan)
