"""Goal parsing, validation against the robot's position, and the goal-reached test."""

import math

import pytest

from sli.runtime.goal import Goal, GoalError, check_goal, goal_reached, make_goal, parse_goal


@pytest.mark.parametrize(
    "text,goal",
    [
        ("2,1", Goal(2.0, 1.0)),
        (" -3.5 , 0.25 ", Goal(-3.5, 0.25)),
        ("1,2,1.57", Goal(1.0, 2.0, 1.57)),
        ("0,0,-3.14", Goal(0.0, 0.0, -3.14)),
        ("1e1,2", Goal(10.0, 2.0)),
    ],
)
def test_parse(text, goal):
    assert parse_goal(text) == goal


@pytest.mark.parametrize(
    "text,match",
    [
        ("2", "x,y or x,y,yaw"),
        ("1,2,3,4", "x,y or x,y,yaw"),
        ("", "x,y or x,y,yaw"),
        ("a,b", "must be numbers"),
        ("1,,2", "must be numbers"),
        ("nan,1", "finite"),
        ("1,inf", "finite"),
        ("1,2,-inf", "finite"),
    ],
)
def test_parse_errors_are_one_line(text, match):
    with pytest.raises(GoalError, match=match) as info:
        parse_goal(text)
    assert "\n" not in str(info.value)


def test_make_goal_from_json_values():
    assert make_goal(1, 2) == Goal(1.0, 2.0, None)
    assert make_goal(1, 2, 0) == Goal(1.0, 2.0, 0.0)
    with pytest.raises(GoalError, match="must be numbers"):
        make_goal(None, 2.0)
    with pytest.raises(GoalError, match="must be numbers"):
        make_goal(1.0, 2.0, {"yaw": 1})
    with pytest.raises(GoalError, match="finite"):
        make_goal(math.nan, 0.0)


def test_check_goal_distance_from_the_robot():
    assert check_goal(Goal(12.0, 16.0), 0.0, 0.0) == Goal(12.0, 16.0)  # exactly 20 m
    with pytest.raises(GoalError, match=r"20\.1 m from the robot, farther than the 20 m"):
        check_goal(Goal(10.0, 0.0), -10.1, 0.0)
    assert check_goal(Goal(30.0, 0.0), 25.0, 0.0, max_distance=5.0) == Goal(30.0, 0.0)
    with pytest.raises(GoalError, match="--max-goal-distance"):
        check_goal(Goal(30.0, 0.0), 0.0, 0.0, max_distance=5.0)


def test_check_goal_rejects_non_finite_goals_built_directly():
    with pytest.raises(GoalError, match="finite"):
        check_goal(Goal(math.inf, 0.0), 0.0, 0.0)
    with pytest.raises(GoalError):
        check_goal(Goal(1.0, 0.0), math.nan, 0.0)  # no pose to measure from: refuse


def test_goal_reached_by_position():
    goal = Goal(1.0, 1.0)
    assert goal_reached(goal, (1.1, 1.1, 2.0))  # 0.14 m away; any yaw
    assert goal_reached(goal, (1.2, 1.2, 0.0))  # 0.28 m: inside the simulator's success radius
    assert not goal_reached(goal, (1.25, 1.25, 0.0))  # 0.35 m
    assert not goal_reached(goal, (1.2, 1.2, 0.0), position_tolerance=0.2)


def test_goal_reached_with_yaw():
    goal = Goal(0.0, 0.0, math.pi)
    assert goal_reached(goal, (0.0, 0.0, -math.pi + 0.2))  # 0.2 rad across the ±π seam
    assert not goal_reached(goal, (0.0, 0.0, 2.7))  # 0.44 rad
    assert goal_reached(goal, (0.0, 0.0, 2.7), yaw_tolerance=0.5)
    assert not goal_reached(goal, (0.5, 0.0, math.pi))  # right yaw, wrong place


def test_goal_is_a_tuple_for_the_observation_builder():
    x, y, yaw = Goal(1.0, 2.0)
    assert (x, y, yaw) == (1.0, 2.0, None)
    assert str(Goal(1.0, 2.0, 0.5)) == "(1.000, 2.000), yaw 0.500 rad"
