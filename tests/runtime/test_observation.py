"""Golden tests of observation spec v1 on small scenes computed by hand.

Grid reminder (docs/observation.md): cell (row, col) has its centre at
x = 3 − (row + 0.5)·0.125 ahead and y = 3 − (col + 0.5)·0.125 to the left of the robot.
"""

import math

import numpy as np
import pytest

from sli.drivers.base import Odometry, Scan, Tracks
from sli.runtime.observation import Observation, ObservationBuilder
from sli.spec import INPUT_NAMES, SPEC_V1

FREE, OCC, UNK, FOOT = SPEC_V1.free, SPEC_V1.occupied, SPEC_V1.unknown, SPEC_V1.footprint
FOOTPRINT_CELLS = [(23, 23), (23, 24), (24, 23), (24, 24)]  # centres 0.088 m from the robot


def build(
    builder=None,
    ranges=None,
    angles=None,
    pose=(0.0, 0.0, 0.0),
    peds=None,
    vel=None,
    goal=None,
    v=0.0,
    omega=0.0,
    **scan,
):
    builder = builder or ObservationBuilder()
    return builder.build(ranges, angles, pose, peds, vel, goal, v, omega, **scan)


def degrees(start, stop, count):
    return np.radians(np.linspace(start, stop, count)).astype(np.float32)


def test_outputs_are_the_model_inputs():
    obs = build(goal=(1.0, 0.0))
    assert obs.sensor_map.shape == (1, 1, 48, 48)
    assert obs.ped_map.shape == (1, 3, 48, 48)
    assert obs.goal.shape == (1, 5)
    for array in (obs.sensor_map, obs.ped_map, obs.goal):
        assert array.dtype == np.float32 and array.flags.c_contiguous
    assert list(obs.feed()) == list(INPUT_NAMES)


def test_arrays_are_reused_and_copy_keeps_a_snapshot():
    builder = ObservationBuilder()
    first = build(builder, goal=(1.0, 0.0))
    kept = first.copy()
    second = build(builder, goal=(2.0, 0.0))
    assert second.goal is first.goal  # preallocated: no allocation per tick
    assert kept.goal[0, 0] == 1.0 and second.goal[0, 0] == 2.0
    assert isinstance(kept, Observation)


def test_wall_straight_ahead_at_one_metre():
    # An endless wall x = 1.0625 m (the middle of row 15, which spans 1.0..1.125 m ahead),
    # seen by 720 beams 0.25° apart within ±89.875°; beams too flat to meet it within 30 m
    # are no-returns.
    angles = degrees(-89.875, 89.875, 720)
    ranges = (1.0625 / np.cos(angles.astype(np.float64))).astype(np.float32)
    ranges[ranges > 30.0] = np.inf
    grid = build(ranges=ranges, angles=angles, range_max=30.0).sensor_map[0, 0]

    assert np.all(grid[15] == OCC)  # the wall, across the whole map
    assert np.all(grid[:15] == UNK)  # behind the wall
    in_front = grid[16:24].copy()
    in_front[7, 23:25] = FREE  # the two footprint cells of row 23
    assert np.all(in_front == FREE)
    behind_robot = grid[24:].copy()
    behind_robot[0, 23:25] = UNK
    assert np.all(behind_robot == UNK)  # outside the 180° field of view
    for cell in FOOTPRINT_CELLS:
        assert grid[cell] == FOOT
    counts = {value: int(np.count_nonzero(grid == value)) for value in (OCC, FREE, UNK, FOOT)}
    assert counts == {OCC: 48, FREE: 8 * 48 - 2, UNK: 2304 - 48 - 382 - 4, FOOT: 4}


def test_field_of_view_edges():
    # 91 no-return beams from −45° to +45°: a cell is seen when a beam crosses it.
    angles = degrees(-45, 45, 91)
    grid = build(ranges=np.full(91, np.inf, np.float32), angles=angles).sensor_map[0, 0]
    assert grid[0, 0] == FREE  # x, y in [2.875, 3]: 43.8°..46.2°, crossed by 44° and 45°
    assert grid[0, 47] == FREE  # its mirror image on the right
    assert grid[0, 1] == FREE  # 42.5°..45°
    assert grid[2, 0] == UNK  # x in [2.625, 2.75], y in [2.875, 3]: 46.3°..48.8°
    assert grid[20, 30] == UNK  # around −62°
    assert grid[10, 23] == FREE  # straight ahead
    assert grid[30, 23] == UNK  # behind
    # every cell, against its corners' bearings (cells with a beam on a sector edge skipped)
    beams = np.degrees(angles.astype(np.float64))
    for row in range(48):
        for col in range(48):
            x0, y0 = 3.0 - (row + 1) * 0.125, 3.0 - (col + 1) * 0.125
            if math.hypot(x0 + 0.0625, y0 + 0.0625) <= 0.17 or x0 < 0:
                continue
            corner = [
                math.degrees(math.atan2(y0 + dy, x0 + dx)) for dx in (0, 0.125) for dy in (0, 0.125)
            ]
            lo, hi = min(corner), max(corner)
            if np.any(np.abs(beams - lo) < 1e-4) or np.any(np.abs(beams - hi) < 1e-4):
                continue
            crossed = bool(np.any((beams > lo) & (beams < hi)))
            assert (grid[row, col] == FREE) == crossed, (row, col)


def test_invalid_beams_are_unknown_and_no_returns_free():
    angles = degrees(-90, 90, 181)
    ranges = np.full(181, np.inf, np.float32)
    ranges[80:101] = np.nan  # −10°..+10°: invalid
    ranges[0:10] = 0.05  # below range_min: invalid too
    grid = build(ranges=ranges, angles=angles, range_min=0.1, range_max=30.0).sensor_map[0, 0]
    assert grid[10, 23] == UNK  # (1.6875, 0.0625): 2°, an invalid beam
    assert grid[10, 15] == FREE  # (1.6875, 1.0625): 32°, a no-return
    assert grid[23, 47] == UNK  # (0.0625, −2.9375): −88.8°, below range_min
    assert OCC not in grid


def test_no_return_is_free_only_up_to_range_max():
    angles = degrees(-5, 5, 11)
    grid = build(ranges=np.full(11, 20.0, np.float32), angles=angles, range_max=2.0)
    grid = grid.sensor_map[0, 0]
    # straight ahead, column 23 (y = 0.0625): cells nearer than 2.0 m are free
    assert grid[8, 23] == FREE  # x = 1.9375
    assert grid[7, 23] == UNK  # x = 2.0625
    assert OCC not in grid


def test_missing_scan_is_all_unknown_but_the_footprint():
    for ranges, angles in ((None, None), (np.zeros(0, np.float32), np.zeros(0, np.float32))):
        grid = build(ranges=ranges, angles=angles).sensor_map[0, 0]
        assert np.count_nonzero(grid == FOOT) == 4
        assert np.count_nonzero(grid == UNK) == 2304 - 4


def test_hits_outside_the_map_do_not_wrap_around():
    angles = degrees(-2, 2, 5)
    grid = build(ranges=np.full(5, 3.5, np.float32), angles=angles).sensor_map[0, 0]
    assert OCC not in grid and grid[0, 23] == FREE


def test_angle_lookup_is_rebuilt_for_new_angles_and_length_is_checked():
    builder = ObservationBuilder(angles=degrees(-90, 90, 181))
    ranges = np.full(91, np.inf, np.float32)
    grid = build(builder, ranges=ranges, angles=degrees(0, 90, 91)).sensor_map[0, 0]
    assert grid[10, 10] == FREE and grid[10, 40] == UNK  # only the left half is seen
    with pytest.raises(ValueError, match="91 ranges but 181 angles"):
        build(builder, ranges=ranges, angles=degrees(-90, 90, 181))


def test_angles_changed_in_place_rebuild_the_lookup():
    # The lookup is keyed on the angle values, not the array: a driver that reuses its angle
    # buffer for a new geometry gets the new one.
    angles = degrees(-60, 60, 121)
    ranges = np.full(121, np.inf, np.float32)
    builder = ObservationBuilder()
    assert build(builder, ranges=ranges, angles=angles).sensor_map[0, 0, 5, 23] == FREE
    angles += np.float32(math.pi)  # the same array, now looking backwards
    grid = build(builder, ranges=ranges, angles=angles).sensor_map[0, 0]
    assert grid[5, 23] == UNK and grid[42, 23] == FREE  # 2.3 m ahead, 2.3 m behind
    assert np.array_equal(grid, build(ranges=ranges, angles=angles.copy()).sensor_map[0, 0])


def test_full_circle_scan_has_no_seam_behind_the_robot():
    angles = np.radians(np.arange(0.0, 360.0, 1.0)).astype(np.float32)  # 0..359°, not ±180°
    grid = build(ranges=np.full(360, 2.0, np.float32), angles=angles).sensor_map[0, 0]
    assert grid[38, 23] == FREE  # behind: x = −1.8125, y = 0.0625
    assert grid[23, 10] == FREE and grid[23, 37] == FREE  # 1.6875 m left and right
    assert grid[23, 2] == UNK  # 2.6875 m left: beyond the 2 m ring of hits


def test_pedestrian_after_a_quarter_turn():
    # Robot at the origin facing +y; a pedestrian at (1, 0) walking at (−1, 0) in odometry
    # coordinates is 1 m to the robot's right, walking to its left: (0, −1) and (0, +1).
    obs = build(
        pose=(0.0, 0.0, math.pi / 2), peds=np.array([[1.0, 0.0]]), vel=np.array([[-1.0, 0.0]])
    )
    presence, vx, vy = obs.ped_map[0]
    # (0, −1) is the corner of rows 23/24 and columns 31/32: the cells whose centres are
    # within 0.3 m form the 4 x 4 block rows 22..25, columns 30..33 (corner cells 0.265 m).
    expected = np.zeros((48, 48), bool)
    expected[22:26, 30:34] = True
    assert np.array_equal(presence == 1.0, expected)
    assert np.count_nonzero(presence) == 16
    np.testing.assert_allclose(vx[expected], 0.0, atol=1e-6)
    np.testing.assert_allclose(vy[expected], 1.0, atol=1e-6)
    assert not vx[~expected].any() and not vy[~expected].any()


def test_pedestrian_disk_is_clipped_at_the_map_edge_and_far_ones_vanish():
    peds = np.array([[3.1, 0.0], [100.0, 0.0], [np.nan, 0.0], [0.0, -3.29]])
    presence = build(peds=peds, vel=np.ones((4, 2))).ped_map[0, 0]
    # (3.1, 0): row 0 cells (x = 2.9375, 0.1625 m short) within 0.3 m: |y| <= 0.252;
    # row 1 (x = 2.8125, 0.2875 m short): |y| <= 0.086
    assert np.flatnonzero(presence[0]).tolist() == [22, 23, 24, 25]
    assert np.flatnonzero(presence[1]).tolist() == [23, 24]
    # (0, −3.29): 0.3525 m beyond column 47's centre at −2.9375: outside every cell
    assert np.count_nonzero(presence) == 6


def test_overlapping_pedestrians_take_the_nearest_velocity_in_any_order():
    peds = np.array([[1.0, 0.1], [1.0, -0.1]])
    vel = np.array([[0.5, 0.0], [-0.5, 0.0]])
    builder = ObservationBuilder()
    a = build(builder, peds=peds, vel=vel).copy()
    b = build(builder, peds=peds[::-1], vel=vel[::-1])
    assert np.array_equal(a.ped_map, b.ped_map)
    vx = a.ped_map[0, 1]
    assert vx[15, 23] == 0.5  # (1.0625, 0.0625): nearer the left pedestrian
    assert vx[15, 24] == -0.5  # (1.0625, −0.0625)


def test_missing_tracks_and_velocities():
    for peds in (None, np.zeros((0, 2))):
        assert not build(peds=peds).ped_map.any()
    obs = build(peds=np.array([[1.0, 0.0]]), vel=None)
    assert obs.ped_map[0, 0].sum() == 16 and not obs.ped_map[0, 1:].any()


def test_goal_behind_with_and_without_yaw():
    goal = build(pose=(0.0, 0.0, math.pi / 2), goal=(0.0, -2.0, -math.pi / 2), v=0.4, omega=-0.2)
    np.testing.assert_allclose(goal.goal[0], [-2.0, 0.0, -math.pi, 0.4, -0.2], atol=1e-6)
    # no yaw: the relative yaw is the goal's bearing (straight behind: ±π)
    no_yaw = build(pose=(1.0, 1.0, 0.0), goal=(-1.0, 1.0)).goal[0]
    np.testing.assert_allclose(no_yaw[:2], [-2.0, 0.0], atol=1e-6)
    assert abs(no_yaw[2]) == pytest.approx(math.pi)
    assert build(goal=(1.0, 1.0, math.nan)).goal[0, 2] == pytest.approx(math.pi / 4)


def test_goal_yaw_is_wrapped():
    g = build(pose=(0.0, 0.0, -3.0), goal=(0.0, 0.0, 3.0)).goal[0]
    assert g[2] == pytest.approx(6.0 - 2 * math.pi, abs=1e-6)


def test_no_goal_is_a_zero_goal_vector():
    goal = build(goal=None, v=0.1, omega=0.2).goal[0]
    np.testing.assert_allclose(goal, [0, 0, 0, 0.1, 0.2], rtol=1e-6)


def test_build_from_robot_readings():
    builder = ObservationBuilder()
    angles = degrees(-90, 90, 181)
    scan = Scan(np.full(181, 1.0625, np.float32), angles, 0, 0.1, 30.0)
    odom = Odometry(1.0, 2.0, math.pi / 2, 0.3, 0.1, 0)
    tracks = Tracks(
        np.array([7]), np.array([[1.0, 3.0]], np.float32), np.array([[0.5, 0.0]], np.float32), 0
    )
    obs = builder.build_from(scan, odom, tracks, (1.0, 5.0)).copy()
    direct = builder.build(
        scan.ranges,
        angles,
        (1.0, 2.0, math.pi / 2),
        tracks.positions,
        tracks.velocities,
        (1.0, 5.0),
        0.3,
        0.1,
        range_min=0.1,
        range_max=30.0,
    )
    for a, b in zip(obs.feed().values(), direct.feed().values(), strict=True):
        assert np.array_equal(a, b)
    np.testing.assert_allclose(obs.goal[0, :2], [3.0, 0.0], atol=1e-6)  # 3 m straight ahead
    assert obs.ped_map[0, 0, 15, 23] == 1.0  # the pedestrian 1 m ahead
    assert obs.ped_map[0, 2, 15, 23] == pytest.approx(-0.5)  # walking to the robot's right
    blind = builder.build_from(None, None, None, None)
    assert np.count_nonzero(blind.sensor_map == UNK) == 2300 and not blind.ped_map.any()
