"""ORCA pedestrians and the ERVO reaction to a beep."""

import numpy as np

from sli.sim.crowd import ervo_push
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world

FAR_GOAL = (50.0, 50.0)  # the robot's goal, out of the way


def _min_gap(world, steps: int) -> float:
    """Smallest centre distance between any two pedestrians over `steps` control steps."""
    best = np.inf
    for _ in range(steps):
        world.step(0.0, 0.0)
        d = world.ped_pos[:, None] - world.ped_pos[None]
        dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(len(world.ped_pos)) * 1e9
        best = min(best, dist.min())
    return best


def test_head_on_pedestrians_pass_without_collision():
    world = custom_world(
        robot_pose=(0.0, -30.0, 0.0),
        goal=FAR_GOAL,
        ped_pos=[(-4.0, 0.0), (4.0, 0.0)],
        ped_goals=[(4.0, 0.0), (-4.0, 0.0)],
    )
    gap = _min_gap(world, 120)
    assert gap >= 2 * world.params.ped_radius - 1e-3
    # ...and they really crossed: each is now near the other's start.
    assert world.ped_pos[0, 0] > 3.0 and world.ped_pos[1, 0] < -3.0


def test_pedestrians_walk_to_their_goal_and_stop():
    world = custom_world(
        robot_pose=(0.0, -30.0, 0.0), goal=FAR_GOAL, ped_pos=[(0.0, 0.0)], ped_goals=[(3.0, 0.0)]
    )
    for _ in range(80):
        world.step(0.0, 0.0)
    assert np.hypot(*(world.ped_pos[0] - (3.0, 0.0))) < world.params.ped_goal_tolerance
    assert not world.ped_moving[0]
    assert np.hypot(*world.ped_vel[0]) < 0.05


def test_pedestrian_that_sees_the_robot_avoids_it_standing():
    world = custom_world(
        robot_pose=(0.0, 0.0, 0.0),
        goal=FAR_GOAL,
        ped_pos=[(-4.0, 0.02)],
        ped_goals=[(4.0, 0.0)],
        params=SimParams(ped_sees_robot=True),
    )
    for _ in range(120):
        world.step(0.0, 0.0)
    assert world.outcome is None
    assert world.min_ped_distance >= world.params.robot_radius + world.params.ped_radius
    assert world.ped_pos[0, 0] > 3.0


def test_by_default_the_robot_is_invisible_and_walked_into():
    world = custom_world(
        robot_pose=(0.0, 0.0, 0.0), goal=FAR_GOAL, ped_pos=[(-4.0, 0.0)], ped_goals=[(4.0, 0.0)]
    )
    for _ in range(120):
        world.step(0.0, 0.0)
    assert world.outcome == "ped_collision"


def _standing_crowd(beep: bool):
    offsets = [(0.6, 0.0), (0.0, 0.7), (-0.5, -0.5), (4.0, -3.0)]
    world = custom_world(robot_pose=(0.0, 0.0, 0.0), goal=FAR_GOAL, ped_pos=offsets)
    start = world.ped_pos.copy()
    for _ in range(3):
        world.step(0.0, 0.0, beep=beep)
    return start, world.ped_pos.copy()


def test_beep_pushes_nearby_pedestrians_away():
    start, after = _standing_crowd(beep=True)
    robot = np.zeros(2)
    d_before = np.hypot(*(start - robot).T)
    d_after = np.hypot(*(after - robot).T)
    near = d_before < 1.0
    assert np.all(d_after[near] > d_before[near] + 0.2)
    # The push points away from the robot: the displacement is radial.
    moved = after[near] - start[near]
    radial = (start[near] - robot) / d_before[near, None]
    cos = np.einsum("ij,ij->i", moved, radial) / np.hypot(*moved.T)
    assert np.all(cos > 0.9)
    # A pedestrian beyond the beep radius does not react.
    assert np.allclose(after[~near], start[~near], atol=0.02)


def test_no_beep_no_push():
    start, after = _standing_crowd(beep=False)
    # Standing pedestrians near a robot that does not beep stay (ORCA only nudges overlaps).
    assert np.allclose(after, start, atol=0.05)


def test_ervo_push_is_unit_vector_within_radius():
    pos = np.array([[0.5, 0.0], [0.0, -0.9], [1.5, 0.0], [0.0, 0.0]])
    push = ervo_push(pos, np.zeros(2), radius=1.0, push=1.0)
    assert np.allclose(push[0], [1.0, 0.0])
    assert np.allclose(push[1], [0.0, -1.0])
    assert np.allclose(push[2], 0.0)
    assert np.allclose(push[3], 0.0)  # on top of the robot: no direction, no push
