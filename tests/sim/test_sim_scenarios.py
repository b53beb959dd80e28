"""Scenario layouts: feasible, as specified, reproducible; replay of real trajectories; errors."""

import dataclasses
import math

import numpy as np
import pytest

from sli.sim.params import SimParams, apply_overrides
from sli.sim.replay import load_trajectories
from sli.sim.scenarios import make_world

P = SimParams()


def _pairwise_min(points: np.ndarray) -> float:
    d = points[:, None] - points[None]
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(len(points)) * 1e9
    return float(dist.min())


@pytest.mark.parametrize("seed", range(40))
def test_random_scenario_is_feasible(seed):
    w = make_world("random", seed)
    assert w.obstacles.count == P.random_obstacles and len(w.ped_ids) == P.n_pedestrians
    half = P.random_arena_size / 2
    bodies = np.vstack([w.robot[:2], w.goal[:2], w.ped_pos, w.ped_goal])
    assert np.all(np.abs(bodies) <= half)
    assert w.obstacles.clearance(w.robot[:2]) > P.robot_radius + P.spawn_clearance
    assert w.obstacles.clearance(w.goal[:2]) > P.robot_radius + P.spawn_clearance
    assert np.all(w.obstacles.clearance(w.ped_pos) > P.ped_radius + P.spawn_clearance)
    assert np.all(w.obstacles.clearance(w.ped_goal) > P.ped_radius + P.spawn_clearance)
    assert _pairwise_min(w.ped_pos) >= 2 * P.ped_radius + P.spawn_clearance
    gap = np.hypot(*(w.ped_pos - w.robot[:2]).T).min()
    assert gap >= P.robot_radius + P.ped_radius + P.robot_ped_spawn_gap
    d = math.dist(w.robot[:2], w.goal[:2])
    assert P.robot_goal_dist_min <= d <= P.robot_goal_dist_max
    speeds = w.ped_speeds
    assert np.all((speeds >= P.ped_pref_speed_min) & (speeds <= P.ped_pref_speed_max))
    # Nothing touches at the start, so no episode ends before it begins.
    w.step(0.0, 0.0)
    assert w.outcome is None


@pytest.mark.parametrize("seed", range(20))
def test_circular_scenario_puts_everyone_on_one_circle_heading_across(seed):
    w = make_world("circular", seed)
    starts = np.vstack([w.robot[:2], w.ped_pos])
    radii = np.hypot(*starts.T)
    assert np.allclose(radii, radii[0]) and P.circle_radius_min <= radii[0] <= P.circle_radius_max
    assert np.allclose(w.goal[:2], -w.robot[:2])
    assert np.allclose(w.ped_goal, -w.ped_pos)
    assert _pairwise_min(w.ped_pos) >= 2 * P.ped_radius + P.spawn_clearance
    gap = np.hypot(*(w.ped_pos - w.robot[:2]).T).min()
    assert gap >= P.robot_radius + P.ped_radius + P.spawn_clearance
    assert w.obstacles.count == 0


def test_circular_repick_walks_back():
    params = dataclasses.replace(P, circular_arrival="repick")
    w = make_world("circular", 4, params)
    starts = w.ped_pos.copy()
    for _ in range(150):
        w.step(0.0, 0.0)
    # Everyone who arrived turned round: their goal is their start again.
    turned = np.all(np.isclose(w.ped_goal, starts), axis=1)
    assert turned.any() and np.all(w.ped_moving)


def test_random_pedestrians_pick_new_goals_on_arrival():
    w = make_world("random", 2)
    first_goals = w.ped_goal.copy()
    for _ in range(200):
        w.step(0.0, 0.0)
    changed = ~np.all(np.isclose(w.ped_goal, first_goals), axis=1)
    assert changed.sum() >= 4 and np.all(w.ped_moving)
    assert np.all(w.obstacles.clearance(w.ped_goal) > P.ped_radius)


def test_replay_reads_real_trajectories(real_data):
    path = real_data / "pedestrians" / "biwi_eth.txt"
    traj = load_trajectories(path)
    assert traj.step_s == 0.4 and len(traj.ids) == 360
    assert traj.positions.shape[0] == (12380 - 780) // 10 + 1
    # First annotated row of the file: frame 780, pedestrian 1 at (8.46, 3.59).
    pos, present = traj.at(0.0, np.array([0]))
    assert present[0] and np.allclose(pos[0], [8.46, 3.59])
    # Halfway between frames 780 and 790 the pedestrian is halfway between the two points.
    pos, _ = traj.at(0.2, np.array([0]))
    assert np.allclose(pos[0], [(8.46 + 9.57) / 2, (3.59 + 3.79) / 2])

    params = dataclasses.replace(P, replay_trajectories=str(path), replay_mode="exact")
    w = make_world("replay", 0, params)
    assert w.scenario == "replay" and w.ped_active.any()
    # Exact replay: the replayed positions follow the file whatever the robot does.
    a, b = make_world("replay", 0, params), make_world("replay", 0, params)
    for _ in range(30):
        a.step(0.6, 0.5, beep=True)
        b.step(0.0, 0.0)
    assert np.array_equal(a.ped_pos[a.ped_active], b.ped_pos[b.ped_active])
    src = a._replay
    expected, present = traj.at(src.t0 + a.time, src.columns)
    assert np.allclose(a.ped_pos[present], expected[present], atol=1e-9)
    # The robot starts clear of everyone present.
    gap = np.hypot(*(w.ped_pos[w.ped_active] - w.robot[:2]).T).min()
    assert gap >= P.robot_radius + P.ped_radius + P.robot_ped_spawn_gap


def test_replay_velocities_take_pedestrians_to_the_next_sample(real_data):
    path = real_data / "pedestrians" / "biwi_hotel.txt"
    params = dataclasses.replace(P, replay_trajectories=str(path), replay_mode="exact")
    w = make_world("replay", 3, params)
    moved = 0
    for _ in range(10):
        before, active = w.ped_pos.copy(), w.ped_active.copy()
        w.step(0.0, 0.0)  # decides velocities at the start of the step, then walks them
        both = active & w.ped_active
        assert np.allclose(w.ped_pos[both], (before + w.ped_vel * 0.1)[both], atol=1e-9)
        moved += int(np.any(np.abs(w.ped_vel[both]) > 0.05))
    assert moved > 0


def _straight_walker(tmp_path, seconds: float = 40.0):
    """A file with one pedestrian walking along y = 0 at 1 m/s (frames 0.4 s apart)."""
    path = tmp_path / "walker.txt"
    frames = range(int(seconds / 0.4) + 1)
    path.write_text("".join(f"{10 * f} 1 {-20.0 + 0.4 * f:.2f} 0.0\n" for f in frames))
    return path


def _reactive_world(path, seed=0):
    params = dataclasses.replace(P, replay_trajectories=str(path))
    return make_world("replay", seed, params), load_trajectories(path)


def test_reactive_replay_walks_the_recorded_course_when_nobody_beeps(real_data):
    w, traj = _reactive_world(real_data / "pedestrians" / "biwi_eth.txt", seed=0)
    src = w._replay
    gaps = []
    for _ in range(100):
        w.step(0.0, 0.0)
        recorded, present = traj.at(src.t0 + w.time, src.columns)
        both = present & w.ped_active
        gaps.extend(np.hypot(*(w.ped_pos[both] - recorded[both]).T))
    # ORCA keeps them apart where the recording has them closer than two body radii, so they
    # do not follow it to the centimetre, but they stay on their course.
    assert len(gaps) > 100 and np.median(gaps) < 0.3


def test_a_beep_pushes_a_replayed_pedestrian_who_then_rejoins_the_course(tmp_path):
    w, traj = _reactive_world(_straight_walker(tmp_path))
    src = w._replay
    recorded_at = lambda: traj.at(src.t0 + w.time, src.columns)[0][0]  # noqa: E731
    # Stand the robot 0.6 m beside the pedestrian's course, just ahead of it.
    w.robot[:] = [recorded_at()[0] + 0.5, -0.6, 0.0, 0.0, 0.0]
    w.odom[:] = w.robot[:3]
    for _ in range(8):
        w.step(0.0, 0.0, beep=True)
    pushed = w.ped_pos[0] - recorded_at()
    assert pushed[1] > 0.3  # away from the robot, which stands at y = -0.6
    for _ in range(40):
        w.step(0.0, 0.0)
    assert np.hypot(*(w.ped_pos[0] - recorded_at())) < 0.1


def test_exact_replay_ignores_the_beep(tmp_path):
    path = _straight_walker(tmp_path)
    params = dataclasses.replace(P, replay_trajectories=str(path), replay_mode="exact")
    w, traj = make_world("replay", 0, params), load_trajectories(path)
    w.robot[:2] = [traj.at(w._replay.t0, w._replay.columns)[0][0][0], -0.6]
    for _ in range(8):
        w.step(0.0, 0.0, beep=True)
    assert np.allclose(w.ped_pos[0], traj.at(w._replay.t0 + w.time, w._replay.columns)[0][0])


def test_obsmat_layout_reads_the_same_ground_positions(tmp_path, real_data):
    rows = (real_data / "pedestrians" / "biwi_eth.txt").read_text().splitlines()[:400]
    plain, obsmat = tmp_path / "plain.txt", tmp_path / "obsmat.txt"
    plain.write_text("\n".join(rows) + "\n")
    lines = []
    for row in rows:
        frame, ped, x, y = row.split()
        # obsmat.txt: frame, id, x, z (height, unused), y, vx, vz, vy in its own notation
        lines.append(f"{float(frame):.7e} {float(ped):.7e} {x} 0.0 {y} 0.1 0.0 -0.1")
    obsmat.write_text("\n".join(lines) + "\n")
    a, b = load_trajectories(plain), load_trajectories(obsmat)
    assert np.array_equal(a.ids, b.ids)
    assert np.array_equal(a.positions, b.positions, equal_nan=True)


# ----- errors -----


@pytest.mark.parametrize(
    "content,message",
    [
        ("", "no trajectory rows"),
        ("1 2 3\n", "line 1: expected 4 columns"),
        ("0 1 1 2 0 0 0 0\n10 1 2 2\n", "line 2: 4 columns after rows of 8"),
        ("0 1 1 0 2 0 inf 0\n", "line 1: non-finite"),
        ("10 1 a b\n", "not numbers"),
        ("10 1 nan 2\n20 1 1 2\n", "non-finite"),
        ("10.5 1 1 2\n20 1 1 2\n", "integers"),
        ("10 1 1 2\n10 1 3 4\n20 1 1 1\n", "twice in one frame"),
        ("10 1 1 2\n", "two distinct frames"),
        ("0 1 1 2\n10 1 1 2\n25 1 1 2\n", "regular grid"),
        ("0 1 1 2\n10 1 2 2\n", "line 2 \\(its last\\).*shorter than one episode"),
    ],
)
def test_bad_trajectory_files_are_rejected_clearly(tmp_path, content, message):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    params = dataclasses.replace(P, replay_trajectories=str(path))
    with pytest.raises(ValueError, match=message):
        make_world("replay", 0, params)


def test_binary_and_missing_trajectory_files(tmp_path):
    blob = tmp_path / "blob.txt"
    blob.write_bytes(b"\xff\xfe\x00\x81" * 10)
    for path, message in ((blob, "not a text file"), (tmp_path / "nope.txt", "cannot read")):
        params = dataclasses.replace(P, replay_trajectories=str(path))
        with pytest.raises(ValueError, match=message):
            make_world("replay", 0, params)
    with pytest.raises(ValueError, match="needs a trajectory file"):
        make_world("replay", 0)


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"ped_radius": -0.3}, "ped_radius must be > 0"),
        ({"fine_step": 0.03}, "whole multiple of fine_step"),
        ({"v_min": 1.0}, "v_min must not exceed v_max"),
        ({"n_pedestrians": -1}, "n_pedestrians must be an integer"),
        ({"random_arrival": "teleport"}, "random_arrival must be one of"),
        ({"track_dropout": 1.5}, "track_dropout"),
        ({"laser_noise": float("nan")}, "NaN"),
        ({"n_pedestrians": 80}, "could not place pedestrian"),
        ({"random_arena_size": 1.0}, "too small"),
    ],
)
def test_bad_parameters_are_rejected_clearly(changes, message):
    params = dataclasses.replace(P, **changes)
    with pytest.raises(ValueError, match=message):
        make_world("random", 0, params)


def test_bad_scenario_name_and_seed():
    with pytest.raises(ValueError, match="unknown scenario"):
        make_world("maze", 0)
    with pytest.raises(ValueError, match="non-negative integer"):
        make_world("random", -1)


def test_parameter_overrides_parse_types():
    params = apply_overrides(P, ["n_pedestrians=4", "ped_sees_robot=false", "beep_radius=1.5"])
    assert params.n_pedestrians == 4 and params.ped_sees_robot is False
    assert params.beep_radius == 1.5
    for bad, message in (("nope=1", "unknown sim parameter"), ("max_steps=x", "expects a int")):
        with pytest.raises(ValueError, match=message):
            apply_overrides(P, [bad])
