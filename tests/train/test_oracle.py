"""The oracle labeller on scripted situations: a beep that obviously helps, and obviously not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.train.oracle import (
    BEEP,
    NO_BEEP,
    REASON_COLLISION,
    REASON_FAR,
    REASON_FREEZE,
    REASON_NO_EFFECT,
    OracleConfig,
    OracleLabeller,
)

# One pedestrian who ignores the robot (so only the beep can move it), no sensor noise.
PARAMS = dataclasses.replace(SimParams(), n_pedestrians=1, ped_sees_robot=False, laser_noise=0.0)


def scripted_world(ped_xy, ped_goal_xy, robot=(0.0, 0.0, 0.0), goal=(4.0, 0.0)):
    """Robot at `robot` heading for `goal`, one pedestrian at `ped_xy` walking to `ped_goal_xy`
    (standing still when they are equal)."""
    world = make_world("circular", 1, PARAMS)
    world.robot[:] = (*robot, 0.0, 0.0)
    world.odom[:] = robot
    world.goal = np.array([*goal, 0.0])
    world.ped_pos[:] = [ped_xy]
    world.ped_goal[:] = [ped_goal_xy]
    world.ped_vel[:] = 0.0
    world.ped_moving[:] = not np.allclose(ped_xy, ped_goal_xy)
    return world


def cautious_straight(world):
    """Drive straight at the goal, stop while a pedestrian body is within 0.25 m ahead."""
    x, y, yaw = world.robot[:3]
    ahead = world.ped_pos - (x, y)
    along = ahead @ (np.cos(yaw), np.sin(yaw))
    gap = np.linalg.norm(ahead, axis=1) - world.params.robot_radius - world.params.ped_radius
    blocked = np.any((along > 0) & (gap < 0.25))
    return (0.0 if blocked else 0.5), 0.0


def test_standing_pedestrian_in_the_way_is_a_beep():
    world = scripted_world((0.75, 0.0), (0.75, 0.0))
    before = world.get_state()
    decision = OracleLabeller(driver=cautious_straight).label(world, cautious_straight(world))
    assert decision.label == BEEP and decision.reason == REASON_FREEZE
    assert decision.without_beep.progress < 0.3 < decision.with_beep.progress
    # the labeller works on copies: the world is where it was
    after = world.get_state()
    assert np.array_equal(before["robot"], after["robot"]) and before["t"] == after["t"]


def walker_towards_a_stopped_robot(x: float):
    """A pedestrian at (x, 0) walking at 0.8 m/s straight through the robot at the origin."""
    world = scripted_world((x, 0.0), (-3.0, 0.0))
    world.ped_vel[:] = [(-0.8, 0.0)]
    world.ped_speeds[:] = 0.8
    return world


def test_pedestrian_walking_into_a_stopped_robot_is_a_beep():
    world = walker_towards_a_stopped_robot(0.95)
    # Over 1.2 s: without a beep they meet after ~0.6 s; a beep holds them at the beep radius.
    labeller = OracleLabeller(OracleConfig(horizon_steps=12), driver=lambda w: (0.0, 0.0))
    decision = labeller.label(world, (0.0, 0.0))
    assert decision.label == BEEP and decision.reason == REASON_COLLISION
    assert decision.without_beep.collided and not decision.with_beep.collided


def test_walker_held_back_only_while_the_beep_lasts_is_a_beep():
    # Over the default 2.5 s horizon a beep of 1 s only postpones the meeting (the walker
    # resumes when it stops, and both rollouts collide); the oracle's beep lasts the horizon.
    world = walker_towards_a_stopped_robot(0.95)
    decision = OracleLabeller(driver=lambda w: (0.0, 0.0)).label(world, (0.0, 0.0))
    assert decision.label == BEEP and decision.reason == REASON_COLLISION
    assert not decision.with_beep.collided


def test_far_pedestrian_is_no_beep_without_rollouts():
    world = scripted_world((0.0, 5.0), (0.0, 5.0))
    decision = OracleLabeller(driver=cautious_straight).label(world, (0.5, 0.0))
    assert decision.label == NO_BEEP and decision.reason == REASON_FAR
    assert decision.with_beep is None


def test_walker_just_outside_the_beep_radius_is_no_beep_yet():
    # On collision course, but a beep sounding this step would push nobody: the label waits
    # for the step at which the walker is in range (the test above).
    world = walker_towards_a_stopped_robot(1.05)
    labeller = OracleLabeller(OracleConfig(horizon_steps=12), driver=lambda w: (0.0, 0.0))
    decision = labeller.label(world, (0.0, 0.0))
    assert decision.label == NO_BEEP and decision.reason == REASON_FAR


def test_pedestrian_behind_the_robot_is_no_beep():
    # Near enough to hear the beep, but the robot drives away from them: the beep changes
    # nothing that matters.
    world = scripted_world((-0.8, 0.0), (-0.8, 0.0))
    decision = OracleLabeller(driver=cautious_straight).label(world, (0.5, 0.0))
    assert decision.label == NO_BEEP and decision.reason == REASON_NO_EFFECT
    assert abs(decision.with_beep.progress - decision.without_beep.progress) < 0.05


def test_with_wait_steps_a_beep_is_needed_only_when_it_cannot_wait():
    # They meet after about 0.6 s: a beep starting 0.2 s from now still holds the walker back,
    # one starting after 0.8 s comes too late.
    def label(wait_steps: int):
        config = OracleConfig(horizon_steps=12, wait_steps=wait_steps)
        labeller = OracleLabeller(config, driver=lambda w: (0.0, 0.0))
        return labeller.label(walker_towards_a_stopped_robot(0.95), (0.0, 0.0))

    early, late = label(2), label(8)
    assert early.label == NO_BEEP and early.reason == REASON_NO_EFFECT
    assert not early.without_beep.collided
    assert late.label == BEEP and late.reason == REASON_COLLISION
    for bad in (0, 12):
        with pytest.raises(ValueError, match="wait_steps"):
            OracleConfig(horizon_steps=12, wait_steps=bad)
