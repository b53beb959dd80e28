"""Simulated UTM-30LX against analytic geometry."""

import math

import numpy as np
import pytest

from sli.sim.laser import Laser
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world

EXACT = SimParams(laser_noise=0.0)
NONE = np.zeros((0, 3)), np.zeros((0, 4))


def test_beam_layout_is_the_utm30lx():
    laser = Laser(SimParams())
    assert laser.angles.dtype == np.float32 and laser.angles.shape == (1081,)
    assert laser.angles[0] == pytest.approx(-math.radians(135))
    assert laser.angles[-1] == pytest.approx(math.radians(135))
    assert np.diff(laser.angles).mean() == pytest.approx(math.radians(0.25), rel=1e-5)
    assert laser.angles[540] == pytest.approx(0.0, abs=1e-7)


def test_wall_at_known_distance():
    laser = Laser(EXACT)
    wall = np.array([[2.0, -50.0, 2.0, 50.0]])  # x = 2, crossing the whole field of view
    ranges = laser.scan(np.zeros(3), NONE[0], wall)
    a = laser.angles.astype(np.float64)
    front = np.abs(a) < math.radians(85)  # 2 / cos(85°) = 23 m, within the 30 m range
    assert np.allclose(ranges[front], 2.0 / np.cos(a[front]), rtol=1e-5, atol=1e-5)
    # Beyond 30 m (|angle| > acos(2/30) = 86.2°) and away from the wall: no return (NaN).
    assert np.all(np.isnan(ranges[np.abs(a) > math.radians(86.5)]))


def test_wall_in_the_robot_frame_follows_the_pose():
    laser = Laser(EXACT)
    wall = np.array([[0.0, 3.0, 10.0, 3.0]])  # y = 3, seen from (5, 0) facing +y
    ranges = laser.scan(np.array([5.0, 0.0, math.pi / 2]), NONE[0], wall)
    assert ranges[540] == pytest.approx(3.0, abs=1e-5)
    # Tilted beam: 3 / cos(30°).
    k = 540 + 120
    assert ranges[k] == pytest.approx(3.0 / math.cos(math.radians(30)), abs=1e-4)


def test_disc_ranges_match_the_circle():
    laser = Laser(EXACT)
    d, r = 3.0, 0.5
    disc = np.array([[0.0, d, r]])  # straight to the left, 90°
    ranges = laser.scan(np.zeros(3), disc, NONE[1])
    a = laser.angles.astype(np.float64) - math.pi / 2
    half = math.asin(r / d)
    inside = np.abs(a) < half - 1e-3
    expected = d * np.cos(a[inside]) - np.sqrt(r**2 - (d * np.sin(a[inside])) ** 2)
    assert np.allclose(ranges[inside], expected, atol=1e-5)
    assert ranges[900] == pytest.approx(d - r, abs=1e-6)  # 90° is beam 540 + 360
    assert np.all(np.isnan(ranges[np.abs(a) > half + 1e-3]))


def test_nearest_object_occludes_the_farther():
    laser = Laser(EXACT)
    disc = np.array([[1.5, 0.0, 0.2]])
    wall = np.array([[4.0, -5.0, 4.0, 5.0]])
    ranges = laser.scan(np.zeros(3), disc, wall)
    assert ranges[540] == pytest.approx(1.3, abs=1e-6)
    assert ranges[540 + 100] == pytest.approx(4.0 / math.cos(math.radians(25)), abs=1e-4)


def test_object_behind_the_sensor_across_the_angle_wrap():
    laser = Laser(EXACT)
    # A wall behind-left: its angular window crosses ±180°, the visible part is near ±135°.
    wall = np.array([[-2.0, -5.0, -2.0, 5.0]])
    ranges = laser.scan(np.zeros(3), NONE[0], wall)
    a = laser.angles.astype(np.float64)
    # The wall's ends (|y| = 5) are at ±(180° - atan(5 / 2)) = ±111.8°.
    back = np.abs(a) > math.radians(112)
    assert back.sum() == 2 * 93
    assert np.allclose(ranges[back], -2.0 / np.cos(a[back]), atol=1e-4)
    assert np.all(np.isnan(ranges[np.abs(a) < math.radians(111.5)]))


def test_range_limits_and_noise():
    params = SimParams(laser_noise=0.01)
    laser = Laser(params)
    wall = np.array([[5.0, -50.0, 5.0, 50.0]])
    ranges = laser.scan(np.zeros(3), NONE[0], wall, np.random.default_rng(0))
    err = ranges[500:580] - 5.0 / np.cos(laser.angles[500:580].astype(np.float64))
    assert 0.005 < err.std() < 0.02 and abs(err.mean()) < 0.005
    far = laser.scan(np.zeros(3), NONE[0], np.array([[40.0, -5.0, 40.0, 5.0]]))
    assert np.all(np.isnan(far))  # beyond 30 m
    near = laser.scan(np.zeros(3), np.array([[0.0, 0.0, 1.0]]), NONE[1])
    assert np.all(np.isnan(near))  # inside a disc: too near for a valid return


def test_box_faces_are_exact():
    from sli.sim.geometry import Obstacles

    box = Obstacles(boxes=[[3.0, 0.0, 0.5, 1.0, 0.0]])  # face at x = 2.5, |y| <= 1
    ranges = Laser(EXACT).scan(np.zeros(3), box.circles, box.segments)
    assert ranges[540] == pytest.approx(2.5, abs=1e-6)
    edge = math.degrees(math.atan2(1.0, 2.5))
    k_in, k_out = 540 + int((edge - 1) * 4), 540 + int((edge + 1) * 4)
    assert ranges[k_in] == pytest.approx(2.5 / math.cos(math.radians((k_in - 540) / 4)), abs=1e-4)
    assert not ranges[k_out] < 3.0  # past the corner: the far face or nothing


@pytest.mark.parametrize("model", ["legs", "discs"])
def test_world_scan_sees_pedestrians(model):
    params = SimParams(laser_noise=0.0, laser_ped_model=model)
    world = custom_world((0.0, 0.0, 0.0), (50.0, 0.0), ped_pos=[(2.0, 0.0)], params=params)
    ranges = world.scan()
    seen = np.flatnonzero(~np.isnan(ranges))
    assert len(seen) > 0 and np.all(np.abs(seen - 540) < 60)
    nearest = np.nanmin(ranges)
    if model == "discs":
        assert nearest == pytest.approx(2.0 - params.ped_radius, abs=1e-6)
    else:
        # Two legs side by side (standing): each leg's near side, inside the body disc.
        assert 2.0 - params.ped_radius < nearest < 2.0
        assert np.isnan(ranges[540])  # the gap between the legs
