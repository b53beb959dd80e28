"""Pedestrian tracks from the robot's own laser (`--pedestrians laser`): every new scan goes
through `sli.perception` with the odometry pose of that tick, so the tracks are in the odometry
frame with the robot's motion taken out.

`LaserPedestrians` serves any robot (its scans and odometry); `WorldLaserTracks` plugs the same
perception into a simulated world in place of the simulated tracker (`sli-eval --pedestrians
laser`), on scans with their own noise generator so that the planner's scans stay those of the
ground-truth run.
"""

from __future__ import annotations

import numpy as np

from sli.drivers.base import Odometry, Scan, Tracks
from sli.perception.classifier import load_classifier
from sli.perception.detector import LegDetector
from sli.perception.pipeline import PeopleFrame, PeoplePerception


def _tracks(frame: PeopleFrame, stamp_ns: int) -> Tracks:
    t = frame.tracks
    return Tracks(
        ids=t.ids.astype(np.int64),
        positions=t.positions.astype(np.float32).reshape(-1, 2),
        velocities=t.velocities.astype(np.float32).reshape(-1, 2),
        stamp_ns=stamp_ns,
    )


class LaserPedestrians:
    def __init__(self, classifier: str = "real") -> None:
        """`classifier`: a bundled leg classifier ("real", "sim") or a classifier file; a
        ClassifierError (a ValueError) says in one line what is wrong with it."""
        self.perception = PeoplePerception(LegDetector(load_classifier(classifier)), keep_timings=0)
        self.frame: PeopleFrame | None = None  # the newest result, legs included
        self.scan_ns: int | None = None  # what the last call's new scan cost (None: no new scan)
        self._tracks: Tracks | None = None
        self._scan_stamp: int | None = None

    def update(self, scan: Scan | None, odom: Odometry | None) -> Tracks | None:
        """Tracks after the newest scan (None before the first scan with odometry)."""
        self.scan_ns = None
        if scan is None or odom is None or scan.stamp_ns == self._scan_stamp:
            return self._tracks
        self._scan_stamp = scan.stamp_ns
        self.frame = self.perception.update(
            scan.ranges, scan.angles, scan.stamp_ns / 1e9, (odom.x, odom.y, odom.yaw)
        )
        self._tracks = _tracks(self.frame, scan.stamp_ns)
        self.scan_ns = self.perception.last_scan_ns
        return self._tracks

    def reset(self) -> None:
        """Forget every person (a new simulated episode: another world); nobody is tracked
        until the next scan, which is not the same as stale tracks."""
        self.perception.tracker.reset()
        self.frame = None
        if self._tracks is not None:
            self._tracks = Tracks(stamp_ns=self._tracks.stamp_ns)


class WorldLaserTracks:
    """A `World.track_source`: the world's report from the laser people tracker, updated once
    per world time step."""

    def __init__(self, seed: int) -> None:
        detector = LegDetector(load_classifier("sim"))  # the simulator's legs
        self.perception = PeoplePerception(detector, keep_timings=0)
        self.rng = np.random.default_rng([seed, 0x1E65])
        self._t = -1
        self._report: tuple = ()

    def __call__(self, world) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        if world.t != self._t:
            self._t = world.t
            ranges = world.robot_scan(self.rng)
            pose = (float(world.odom[0]), float(world.odom[1]), float(world.odom[2]))
            t = self.perception.update(ranges, world.laser_angles, world.time, pose).tracks
            self._report = (t.stamp, t.ids, t.positions, t.velocities)
        return self._report
