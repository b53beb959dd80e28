"""One scan in, people out: legs (laser frame), paired into people, tracked in the odometry
frame with the robot's motion taken out by the pose of the scan.

The laser frame is the robot frame (the sensor on the robot's centre, as on our TurtleBot 2 and
in the simulator). Without a pose the tracks stay in the laser frame (a recording without
odometry).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from sli.perception.detector import LegDetector, Legs
from sli.perception.pairing import DEFAULT_MAX_PAIR_M, pair_legs
from sli.perception.tracker import PersonTracker, TrackerConfig, TrackReport

PAIR_STD_M = 0.06  # a two-leg midpoint: the legs swing about it
SINGLE_STD_M = 0.12  # a lone leg is up to half a stride away from the person's centre


@dataclass
class PerceptionStats:
    scans: int = 0
    clusters: int = 0
    dropped_clusters: int = 0  # clusters beyond the segmentation cap, never classified
    capped_scans: int = 0  # scans that hit the cap
    legs: int = 0
    people: int = 0  # person detections (pairs and lone legs) fed to the tracker
    tracks_born: int = 0
    scan_ms: list[float] = field(default_factory=list, repr=False)

    def counts(self) -> dict[str, int]:
        return {k: v for k, v in self.__dict__.items() if k != "scan_ms"}

    def summary(self) -> dict:
        """The counts and the median and p99 of the kept per-scan times (ms)."""
        ms = np.asarray(self.scan_ms)
        timing = {}
        if len(ms):
            timing = {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99))}
        return {**self.counts(), "scan_ms": timing}


@dataclass(frozen=True)
class PeopleFrame:
    """The result of one scan."""

    legs: Legs  # laser frame
    tracks: TrackReport  # odometry frame (laser frame without a pose)


class PeoplePerception:
    def __init__(
        self,
        detector: LegDetector | None = None,
        tracker: TrackerConfig | None = None,
        max_pair: float = DEFAULT_MAX_PAIR_M,
        keep_timings: int = 100_000,
    ) -> None:
        """`keep_timings`: how many per-scan times `stats.scan_ms` keeps (0: none; the robot
        loop keeps its own histogram)."""
        self.detector = detector or LegDetector()
        self.tracker = PersonTracker(tracker)
        self.max_pair = max_pair
        self.stats = PerceptionStats()
        self.last_scan_ns = 0  # what the newest scan cost
        self._keep_timings = keep_timings

    def update(
        self,
        ranges: np.ndarray,
        angles: np.ndarray,
        stamp: float,
        pose: tuple[float, float, float] | None = None,
    ) -> PeopleFrame:
        """Process one scan taken at `stamp` (s) from `pose` (x, y, yaw in the odometry frame)."""
        start = time.perf_counter_ns()
        legs = self.detector(ranges, angles)
        people, paired = pair_legs(legs.positions, self.max_pair)
        if pose is not None and len(people):
            x, y, yaw = pose
            c, s = math.cos(yaw), math.sin(yaw)
            people = people @ np.array([[c, s], [-s, c]]) + (x, y)
        std = np.where(paired, PAIR_STD_M, SINGLE_STD_M)
        report = self.tracker.update(stamp, people, std)
        s = self.stats
        s.scans += 1
        s.clusters += legs.clusters
        s.dropped_clusters += legs.dropped
        s.capped_scans += legs.dropped > 0
        s.legs += len(legs.positions)
        s.people += len(people)
        s.tracks_born = self.tracker.births
        self.last_scan_ns = time.perf_counter_ns() - start
        if len(s.scan_ms) < self._keep_timings:
            s.scan_ms.append(self.last_scan_ns / 1e6)
        return PeopleFrame(legs, report)
