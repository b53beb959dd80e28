"""World stepping: robot limits, outcomes of scripted episodes, bumpers, determinism, snapshots."""

import math

import numpy as np
import pytest

from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.robot import integrate
from sli.sim.scenarios import custom_world, make_world


def _digest(world) -> bytes:
    parts = [world.robot, world.odom, world.ped_pos, world.ped_vel, world.ped_goal]
    return b"".join(np.ascontiguousarray(p).tobytes() for p in parts)


def _drive(world, steps, v=0.4, omega=0.2, beep_every=7):
    digests = []
    for k in range(steps):
        world.step(v, omega * math.sin(k / 5.0), beep=k % beep_every == 0)
        digests.append(_digest(world) + world.scan().tobytes())
    return digests


# ----- robot -----


def test_robot_respects_velocity_and_acceleration_limits():
    p = SimParams()
    state = np.zeros(5)
    trace = integrate(state, (0.6, 0.9), 150, p)
    dv = np.diff(np.concatenate([[0.0], trace[:, 3]])) / p.fine_step
    dw = np.diff(np.concatenate([[0.0], trace[:, 4]])) / p.fine_step
    assert dv.max() <= p.accel_v + 1e-9 and dw.max() <= p.accel_w + 1e-9
    assert trace[-1, 3] == pytest.approx(0.6) and trace[-1, 4] == pytest.approx(0.9)
    stop = integrate(state, (0.0, 0.0), 150, p)
    dv = np.diff(np.concatenate([[0.6], stop[:, 3]])) / p.fine_step
    dw = np.diff(np.concatenate([[0.9], stop[:, 4]])) / p.fine_step
    assert dv.min() >= -p.decel_v - 1e-9 and dw.min() >= -p.decel_w - 1e-9
    assert stop[-1, 3] == 0.0 and stop[-1, 4] == 0.0


def test_speeding_up_takes_the_kobuki_acceleration_time():
    p = SimParams()
    trace = integrate(np.zeros(5), (0.6, 0.0), 150, p)
    t_full = (np.argmax(trace[:, 3] >= 0.6 - 1e-12) + 1) * p.fine_step
    assert t_full == pytest.approx(0.6 / p.accel_v, abs=p.fine_step)


def test_commands_are_clamped_to_the_action_bounds():
    world = custom_world((0.0, 0.0, 0.0), (50.0, 0.0))
    world.set_command(2.0, -5.0)
    assert tuple(world.command) == (0.6, -0.9)
    world.set_command(-1.0, 5.0)
    assert tuple(world.command) == (0.0, 0.9)
    with pytest.raises(ValueError, match="finite"):
        world.set_command(float("nan"), 0.0)


def test_arc_matches_circle_geometry():
    p = SimParams()
    w = math.pi / (600 * p.fine_step)  # half a turn in 600 fine steps
    state = np.array([0.0, 0.0, 0.0, w, w])  # already at speed: radius 1 m
    integrate(state, (w, w), 600, p)
    assert state[0] == pytest.approx(0.0, abs=1e-9)
    assert state[1] == pytest.approx(2.0, abs=1e-9)


def test_subdividing_time_does_not_change_the_result():
    a = make_world("random", 5)
    b = make_world("random", 5)
    for _ in range(30):
        a.set_command(0.5, 0.3)
        b.set_command(0.5, 0.3)
        a.advance(10)
        for chunk in (3, 1, 6):
            b.advance(chunk)
    assert _digest(a) == _digest(b)


# ----- outcomes of scripted episodes -----


def test_reaching_the_goal_is_success():
    world = custom_world((0.0, 0.0, 0.0), (2.0, 0.0))
    steps = 0
    while not world.done:
        world.step(0.6, 0.0)
        steps += 1
    assert world.outcome == "success"
    # 1.7 m to the tolerance circle; 1.2 s of acceleration covers 0.36 m.
    assert world.outcome_time == pytest.approx(1.2 + (1.7 - 0.36) / 0.6, abs=0.02)
    assert steps == math.ceil(world.outcome_time / 0.1 - 1e-9)


def test_standing_still_times_out_after_max_steps():
    world = custom_world((0.0, 0.0, 0.0), (3.0, 0.0), params=SimParams(max_steps=50))
    for _ in range(50):
        assert not world.done
        world.step(0.0, 0.0)
    assert world.outcome == "timeout" and world.outcome_time == pytest.approx(5.0)


def test_driving_into_a_box_is_an_obstacle_collision_and_presses_the_bumper():
    box = Obstacles(boxes=[[1.5, 0.0, 0.2, 0.5, 0.0]])
    world = custom_world((0.0, 0.0, 0.0), (4.0, 0.0), obstacles=box)
    while not world.done:
        world.step(0.5, 0.0)
    assert world.outcome == "obs_collision"
    # The front of the robot meets the box face (x = 1.3) when its centre is at 1.13: 0.25 m
    # while speeding up for 1 s, then 0.88 m at 0.5 m/s.
    assert world.outcome_time == pytest.approx(1.0 + 0.88 / 0.5, abs=0.011)
    assert world.bumper == 2  # centre bumper


def test_pedestrian_walking_into_the_robot_is_a_pedestrian_collision():
    params = SimParams(ped_sees_robot=False)
    world = custom_world(
        (0.0, 0.0, 0.0),
        (5.0, 0.0),
        ped_pos=[(0.0, 3.0)],
        ped_goals=[(0.0, -3.0)],
        params=params,
    )
    while not world.done:
        world.step(0.0, 0.0)
    assert world.outcome == "ped_collision"
    assert world.min_ped_distance < params.robot_radius + params.ped_radius
    assert world.bumper == 4  # contact on the robot's left


def test_collision_wins_over_success_in_the_same_fine_step():
    # The robot starts inside its goal circle and touching a post: both happen at once.
    post = Obstacles(circles=[[0.3, 0.0, 0.2]])
    world = custom_world((0.0, 0.0, 0.0), (0.1, 0.0), obstacles=post)
    world.step(0.0, 0.0)
    assert world.outcome == "obs_collision"
    assert world.outcome_time == pytest.approx(world.params.fine_step)
    # Touching a pedestrian and a post at once counts as the pedestrian collision.
    world = custom_world((0.0, 0.0, 0.0), (0.1, 0.0), ped_pos=[(-0.4, 0.0)], obstacles=post)
    world.step(0.0, 0.0)
    assert world.outcome == "ped_collision"


def test_outcome_stays_once_decided():
    world = custom_world((0.0, 0.0, 0.0), (1.0, 0.0))
    while not world.done:
        world.step(0.6, 0.0)
    t = world.outcome_time
    for _ in range(20):
        world.step(0.6, 0.0)
    assert world.outcome == "success" and world.outcome_time == t


# ----- determinism and snapshots -----


@pytest.mark.parametrize("scenario", ["random", "circular"])
def test_same_seed_same_episode_bit_for_bit(scenario):
    a, b = make_world(scenario, 11), make_world(scenario, 11)
    assert _drive(a, 60) == _drive(b, 60)
    assert _digest(make_world(scenario, 12)) != _digest(make_world(scenario, 11))


def test_copy_and_state_roll_out_identically():
    world = make_world("random", 3, SimParams(track_noise_pos=0.05, track_dropout=0.2))
    _drive(world, 25)
    snapshot = world.get_state()
    twin = world.copy()
    future = _drive(world, 40)
    assert _drive(twin, 40) == future
    world.set_state(snapshot)
    assert _drive(world, 40) == future


def test_reading_sensors_does_not_change_the_dynamics():
    quiet, busy = make_world("random", 8), make_world("random", 8)
    for _ in range(40):
        quiet.step(0.4, 0.1)
        busy.step(0.4, 0.1)
        busy.scan()
        busy.tracks()
    assert _digest(quiet) == _digest(busy)


def test_odometry_noise_makes_the_odom_frame_drift():
    params = SimParams(odom_noise_v=0.05, odom_noise_w=0.05)
    world = custom_world((0.0, 0.0, 0.0), (50.0, 0.0), params=params, ped_pos=[(3.0, 2.0)])
    for _ in range(100):
        world.step(0.5, 0.3)
    drift = np.hypot(*(world.odom[:2] - world.robot[:2]))
    assert 1e-4 < drift < 1.0
    # Tracks and the goal are reported in that drifting frame, consistently with odometry.
    _, _, pos, _ = world.tracks()
    rel_true = world.ped_pos[0] - world.robot[:2]
    rel_odom = pos[0] - world.odom[:2]
    assert np.hypot(*rel_true) == pytest.approx(np.hypot(*rel_odom))
    goal = world.goal_in_odom
    assert np.hypot(*(goal[:2] - world.odom[:2])) == pytest.approx(
        np.hypot(*(world.goal[:2] - world.robot[:2]))
    )
