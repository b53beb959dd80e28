"""The privileged expert planner: reaches goals around obstacles and pedestrians."""

import numpy as np

from sli.sim.expert import ExpertConfig, ExpertPlanner
from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world, make_world
from sli.spec import SPEC_V1


def _drive(world, expert):
    while not world.done:
        world.step(*expert.act(world))
    return world.outcome


def test_reaches_the_goal_in_an_empty_world():
    world = custom_world((0.0, 0.0, 2.0), (4.0, 1.0))
    assert _drive(world, ExpertPlanner()) == "success"
    assert world.outcome_time < 12.0


def test_goes_around_a_box_straight_in_its_way():
    box = Obstacles(boxes=[[2.0, 0.0, 0.3, 0.8, 0.0]])
    world = custom_world((0.0, 0.0, 0.0), (4.5, 0.0), obstacles=box)
    assert _drive(world, ExpertPlanner()) == "success"


def _closest_obstacle_pass(world, expert) -> float:
    closest = np.inf
    while not world.done:
        world.step(*expert.act(world))
        gap = world.obstacles.clearance(world.robot[None, :2])[0] - world.params.robot_radius
        closest = min(closest, float(gap))
    assert world.outcome == "success"
    return closest


def test_passes_obstacles_no_closer_than_a_cell_of_the_planners_map():
    # A clone sees obstacles on the observation grid; a margin finer than a cell (the expert
    # once passed boxes at 3 cm) is one it cannot learn.
    for boxes in (
        [[2.0, 0.0, 0.3, 0.8, 0.0]],
        [[1.5, 0.6, 0.5, 0.5, 0.0], [2.5, -0.6, 0.5, 0.5, 0.0]],
    ):
        world = custom_world((0.0, 0.0, 0.0), (4.5, 0.0), obstacles=Obstacles(boxes=boxes))
        assert _closest_obstacle_pass(world, ExpertPlanner()) >= SPEC_V1.resolution


def test_avoids_a_pedestrian_that_does_not_avoid_it():
    params = SimParams(ped_sees_robot=False)
    world = custom_world(
        (0.0, 0.0, 0.0),
        (6.0, 0.0),
        ped_pos=[(7.0, 0.05)],
        ped_goals=[(-3.0, 0.05)],
        ped_speeds=[0.8],
        params=params,
    )
    assert _drive(world, ExpertPlanner()) == "success"
    assert world.min_ped_distance > params.robot_radius + params.ped_radius


def test_commands_are_in_bounds_deterministic_and_leave_the_world_alone():
    world = make_world("random", 4)
    for _ in range(5):
        world.step(0.3, 0.2)
    before = world.get_state()
    expert = ExpertPlanner()
    v, omega = expert.act(world)
    assert (v, omega) == ExpertPlanner().act(world)
    assert 0.0 <= v <= 0.6 and -0.9 <= omega <= 0.9
    after = world.get_state()
    assert all(
        np.array_equal(before[k], after[k]) for k in ("robot", "ped_pos", "ped_vel", "t", "command")
    )


def test_good_baseline_on_random_episodes_among_pedestrians_that_yield():
    expert, params = ExpertPlanner(), SimParams(ped_sees_robot=True)
    outcomes = [_drive(make_world("random", seed, params), expert) for seed in range(12)]
    assert outcomes.count("success") >= 10


def _wall_across_the_way():
    """A wall square across the way to a goal straight behind it: left and right round are
    equally short."""
    wall = Obstacles(boxes=[[1.0, 0.0, 0.3, 1.6, 0.0]])
    return custom_world((0.0, 0.0, 0.0), (3.0, 0.0), obstacles=wall)


def _yaw_rate_command(world, yaw_rate: float, config: ExpertConfig | None = None) -> float:
    """The expert's ω in `world` while the robot already turns at `yaw_rate`."""
    world.robot[4] = yaw_rate
    return ExpertPlanner(config).act(world)[1]


def test_keeps_turning_the_way_it_turns_when_both_ways_round_are_equal():
    # Both ways round are equal, so the robot should go on the way it already turns. (A heading
    # score that counted facing straight through the wall as facing the path made it swap sides.)
    world = _wall_across_the_way()
    for config in (ExpertConfig(), ExpertConfig(w_turn_change=0.0)):
        assert _yaw_rate_command(world, 0.4, config) > 0
        assert _yaw_rate_command(world, -0.4, config) < 0


def test_the_cost_of_changing_the_yaw_rate_settles_a_near_tie_for_the_current_turn():
    # Facing the same wall while barely turning left: without the cost the sides are so close
    # that the choice is arbitrary (the right turn wins); with it the robot goes on turning left.
    world = _wall_across_the_way()
    assert ExpertConfig().w_turn_change > 0
    assert _yaw_rate_command(world, 0.02) > 0
    assert _yaw_rate_command(world, 0.02, ExpertConfig(w_turn_change=0.0)) < 0
