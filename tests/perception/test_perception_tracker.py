"""The person tracker: velocities, confirmation, coasting, deletion, robot motion."""

from __future__ import annotations

import numpy as np

from sli.perception.detector import LegDetector
from sli.perception.features import FEATURE_NAMES
from sli.perception.pipeline import PeoplePerception
from sli.perception.tracker import PersonTracker, TrackerConfig
from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world


def walk(tracker, steps, start=0, velocity=(0.8, -0.3), dt=0.1, seen=lambda k: True):
    rng = np.random.default_rng(1)
    report = None
    for k in range(start, start + steps):
        t = k * dt
        z = np.array([[1.0 + velocity[0] * t, 2.0 + velocity[1] * t]])
        z += rng.normal(0.0, 0.03, z.shape)
        report = tracker.update(t, z if seen(k) else np.zeros((0, 2)), np.full(1, 0.06))
    return report


def test_a_walking_person_gets_one_confirmed_track_with_its_velocity():
    tracker = PersonTracker()
    assert len(walk(tracker, 2).ids) == 0  # tentative until the third hit
    report = walk(tracker, 40, start=2)
    assert report.ids.tolist() == [1]
    assert np.allclose(report.velocities[0], (0.8, -0.3), atol=0.1)


def test_an_occluded_person_coasts_and_keeps_its_id():
    tracker = PersonTracker()
    report = walk(tracker, 60, seen=lambda k: not 30 <= k < 37)  # hidden for 0.7 s
    assert report.ids.tolist() == [1] and tracker.births == 1
    assert not report.coasting[0]


def test_a_person_gone_longer_than_the_coast_time_is_deleted():
    tracker = PersonTracker(TrackerConfig(coast_s=0.5))
    walk(tracker, 20)
    assert len(tracker) == 1
    report = walk(tracker, 6, start=20, seen=lambda k: False)
    assert len(report.ids) == 0 and len(tracker) == 0


def test_two_people_crossing_far_apart_keep_their_ids():
    tracker = PersonTracker()
    for k in range(50):
        t = 0.1 * k
        z = np.array([[t * 0.8, 0.0], [4.0 - t * 0.8, 1.5]])
        report = tracker.update(t, z, np.full(2, 0.06))
    assert report.ids.tolist() == [1, 2]
    assert report.positions[0, 0] > report.positions[1, 0]  # they passed each other


class NarrowClustersAreLegs:
    """Clusters narrower than 0.5 m are legs."""

    threshold = 0.5

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        return (features[:, FEATURE_NAMES.index("width")] < 0.5).astype(np.float32)


def test_a_standing_person_stays_put_in_the_odometry_frame_while_the_robot_turns():
    params = SimParams()
    world = custom_world((0.0, 0.0, 0.0), (9.0, 0.0), obstacles=Obstacles(), params=params)
    person = np.array([2.5, 1.0])
    offset = np.array([0.0, params.leg_spacing / 2])
    legs = np.array([[*(person + offset), 0.08], [*(person - offset), 0.08]])
    # A plain width rule keeps the learned model out of what this test is about: the motion
    # compensation.
    rule = NarrowClustersAreLegs()
    perception = PeoplePerception(LegDetector(rule))
    rng = np.random.default_rng(0)
    for _ in range(40):
        world.set_command(0.3, 0.6)
        world.advance(10)
        x, y, yaw = world.robot[:3]
        ranges = world._laser.scan(world.robot[:3], legs, np.zeros((0, 4)), rng, np.inf)
        report = perception.update(ranges, world.laser_angles, world.time, (x, y, yaw)).tracks
    assert len(report.ids) == 1
    assert np.linalg.norm(report.positions[0] - person) < 0.15
    assert np.linalg.norm(report.velocities[0]) < 0.15
