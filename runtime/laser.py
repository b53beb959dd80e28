"""The laser's settings that the runtime applies to every scan before the observation.

urg_node's `angle_min`/`angle_max` keep only the beams inside that window (the rest become
invalid, NaN, so that a part of the robot seen by the laser is not an obstacle) and `skip`
passes one scan in `skip + 1`. The mount pose does not touch the scan: the observation builder
traces the beams from it (`ObservationBuilder(laser_pose=...)`) and ROS 2 gets it as the
`base_link -> laser` transform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sli.drivers.base import Scan


@dataclass(frozen=True)
class LaserSettings:
    x: float = 0.0  # mount pose on the base, robot frame (m, rad)
    y: float = 0.0
    yaw: float = 0.0
    angle_min: float = -math.pi  # beams kept, laser frame (rad)
    angle_max: float = math.pi
    skip: int = 0  # scans dropped between two passed on
    frame_id: str = "laser"

    def __post_init__(self) -> None:
        if not self.angle_min < self.angle_max:
            raise ValueError(
                f"laser angle_min must be below angle_max, got {self.angle_min:g} "
                f">= {self.angle_max:g}"
            )
        if self.skip < 0:
            raise ValueError(f"laser skip must be >= 0, got {self.skip}")

    @property
    def mount(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


class ScanFilter:
    """Applies the angle window and `skip` of `LaserSettings`; the identity when both are off."""

    def __init__(self, settings: LaserSettings) -> None:
        self.settings = settings
        self._crops = settings.angle_min > -math.pi or settings.angle_max < math.pi
        self._angles: np.ndarray | None = None  # the angle array the mask was made for
        self._outside: np.ndarray | None = None
        self._last_in: Scan | None = None
        self._passed: Scan | None = None
        self._count = 0

    def __call__(self, scan: Scan | None) -> Scan | None:
        if scan is None or scan is self._last_in:
            return self._passed if scan is not None else None
        self._last_in = scan
        if self._count % (self.settings.skip + 1) == 0:
            self._passed = self._crop(scan) if self._crops else scan
        self._count += 1
        return self._passed

    def _crop(self, scan: Scan) -> Scan:
        if self._angles is None or not np.array_equal(self._angles, scan.angles):
            low, high = self.settings.angle_min, self.settings.angle_max
            self._angles = scan.angles.copy()
            self._outside = (scan.angles < low) | (scan.angles > high)
        ranges = scan.ranges.copy()
        ranges[self._outside] = np.nan
        return replace(scan, ranges=ranges)
