"""The laser's mount pose, angle window and skip, applied before the observation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sli.drivers.base import Scan
from sli.runtime.laser import LaserSettings, ScanFilter
from sli.runtime.observation import ObservationBuilder
from sli.spec import SPEC_V1

ANGLES = np.linspace(-math.pi, math.pi, 721, endpoint=False).astype(np.float32)


def sensor_map(builder: ObservationBuilder, ranges: np.ndarray, angles=ANGLES) -> np.ndarray:
    obs = builder.build(ranges, angles, (0.0, 0.0, 0.0), None, None, None, 0.0, 0.0,
                        range_min=0.05, range_max=30.0)  # fmt: skip
    return obs.sensor_map[0, 0].copy()


def cell(x: float, y: float) -> tuple[int, int]:
    half, res = SPEC_V1.half_extent, SPEC_V1.resolution
    return math.floor((half - x) / res), math.floor((half - y) / res)


def test_identity_mount_is_the_unmounted_builder():
    rng = np.random.default_rng(3)
    ranges = rng.uniform(0.3, 4.0, len(ANGLES)).astype(np.float32)
    ranges[::17] = np.inf
    ranges[::23] = np.nan
    plain = sensor_map(ObservationBuilder(), ranges)
    mounted = sensor_map(ObservationBuilder(laser_pose=(0.0, 0.0, 0.0)), ranges)
    assert np.array_equal(plain, mounted)


def test_a_yawed_mount_equals_the_scan_with_rotated_angles():
    ranges = np.full(len(ANGLES), 2.0, np.float32)
    ranges[:100] = np.inf  # a no-return sector, so the rotation shows in free space too
    yaw = math.pi / 2
    mounted = sensor_map(ObservationBuilder(laser_pose=(0.0, 0.0, yaw)), ranges)
    rotated = sensor_map(ObservationBuilder(), ranges, (ANGLES + yaw).astype(np.float32))
    assert np.array_equal(mounted, rotated)
    assert not np.array_equal(mounted, sensor_map(ObservationBuilder(), ranges))


def test_an_offset_mount_places_hits_and_free_space_from_the_laser():
    """A laser 0.5 m ahead of the centre, facing backwards, sees a wall 1 m behind itself: the
    hit is at x = -0.5 on the robot, the space between is free, the space beyond unknown."""
    builder = ObservationBuilder(laser_pose=(0.5, 0.0, math.pi))
    angles = np.array([-0.01, 0.0, 0.01], np.float32)
    ranges = np.array([1.0, 1.0, 1.0], np.float32)
    grid = sensor_map(builder, ranges, angles)
    assert grid[cell(-0.5 - 1e-3, -1e-3)] == SPEC_V1.occupied  # the beam at 0
    assert grid[cell(0.3, 0.01)] == SPEC_V1.free  # between the laser and the centre
    assert grid[cell(-1.0, 0.01)] == SPEC_V1.unknown  # behind the wall
    assert grid[cell(0.8, 0.01)] == SPEC_V1.unknown  # behind the laser: no beam goes there
    assert grid[cell(0.0, 0.0)] == SPEC_V1.footprint  # the footprint stays on the robot


def scan(stamp: int, ranges=None) -> Scan:
    values = np.full(len(ANGLES), 3.0, np.float32) if ranges is None else ranges
    return Scan(values, ANGLES, stamp, 0.05, 30.0)


def test_angle_window_makes_the_beams_outside_invalid():
    settings = LaserSettings(angle_min=-1.0, angle_max=1.0)
    filtered = ScanFilter(settings)(scan(1))
    outside = (ANGLES < -1.0) | (ANGLES > 1.0)
    assert np.isnan(filtered.ranges[outside]).all()
    assert (filtered.ranges[~outside] == 3.0).all()


def test_skip_passes_one_scan_in_skip_plus_one():
    scan_filter = ScanFilter(LaserSettings(skip=2))
    scans = [scan(i) for i in range(7)]
    passed = [scan_filter(s).stamp_ns for s in scans]
    assert passed == [0, 0, 0, 3, 3, 3, 6]
    assert scan_filter(scans[6]) is scan_filter(scans[6])  # the same scan read twice: no count
    assert scan_filter(None) is None


def test_identity_filter_returns_the_scan_itself():
    s = scan(5)
    assert ScanFilter(LaserSettings())(s) is s


def test_refused_settings():
    with pytest.raises(ValueError, match="angle_min must be below angle_max"):
        LaserSettings(angle_min=0.5, angle_max=0.5)
