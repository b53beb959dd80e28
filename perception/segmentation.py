"""Split a laser scan into clusters of neighbouring points (jump distance, minimum size).

Works on any beam geometry: only the valid beams (finite, positive range up to `max_range`)
become points, and two consecutive points belong to one cluster when they are closer than
`jump` metres. Invalid beams between two points neither split nor join a cluster: the distance
of the points decides. At most `max_clusters` clusters are kept (the nearest ones) so that a
pathological scan costs a bounded time; `Clusters.dropped` counts the rest.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

DEFAULT_JUMP_M = 0.13  # the clustering distance of the annotated leg recordings
DEFAULT_MIN_POINTS = 3
DEFAULT_MAX_RANGE_M = 10.0  # legs farther away get too few beams to be told from clutter
DEFAULT_MAX_CLUSTERS = 256


@dataclass(frozen=True)
class Clusters:
    """Clusters of one scan in the laser frame. Point arrays hold every kept cluster's points
    back to back; cluster i owns points `starts[i] : starts[i] + counts[i]`."""

    x: np.ndarray  # [m] float64
    y: np.ndarray  # [m] float64
    starts: np.ndarray  # [k] int64
    counts: np.ndarray  # [k] int64
    gap_before: np.ndarray  # [k] distance to the previous point of the scan (inf: none)
    gap_after: np.ndarray  # [k] distance to the next point of the scan (inf: none)
    rise_before: np.ndarray  # [k] range of the previous point minus the first one's (inf: none)
    rise_after: np.ndarray  # [k] range of the next point minus the last one's (inf: none)
    dropped: int  # clusters left out by the cap

    def __len__(self) -> int:
        return len(self.starts)

    @functools.cached_property
    def labels(self) -> np.ndarray:
        """Cluster index of every point [m]."""
        return np.repeat(np.arange(len(self.starts)), self.counts)

    @functools.cached_property
    def centroids(self) -> np.ndarray:
        """Cluster centroids [k, 2] in the laser frame (the features and the legs share them)."""
        if not len(self.starts):
            return np.zeros((0, 2))
        sums = np.add.reduceat(np.column_stack([self.x, self.y]), self.starts)
        return sums / self.counts[:, None]


class _Trig:
    """cos/sin of the last beam geometry seen (scans of one sensor share their angles)."""

    def __init__(self) -> None:
        self._angles = np.zeros(0, np.float64)
        self._cos = self._sin = self._angles

    def __call__(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if angles.shape != self._angles.shape or not np.array_equal(angles, self._angles):
            self._angles = np.array(angles, np.float64)
            self._cos, self._sin = np.cos(self._angles), np.sin(self._angles)
        return self._cos, self._sin


class Segmenter:
    def __init__(
        self,
        jump: float = DEFAULT_JUMP_M,
        min_points: int = DEFAULT_MIN_POINTS,
        max_range: float = DEFAULT_MAX_RANGE_M,
        max_clusters: int = DEFAULT_MAX_CLUSTERS,
    ) -> None:
        if not (jump > 0 and min_points >= 1 and max_range > 0 and max_clusters >= 1):
            raise ValueError("segmentation needs jump > 0, min_points >= 1, max_range > 0")
        self.jump, self.min_points = float(jump), int(min_points)
        self.max_range, self.max_clusters = float(max_range), int(max_clusters)
        self._trig = _Trig()

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> Clusters:
        r = np.asarray(ranges, np.float64).ravel()
        a = np.asarray(angles, np.float64).ravel()
        if len(r) != len(a):
            raise ValueError(f"scan has {len(r)} ranges but {len(a)} angles")
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(r) & (r > 0.0) & (r <= self.max_range)
        idx = np.flatnonzero(valid & np.isfinite(a))
        if len(idx) < self.min_points:
            return _empty()
        cos, sin = self._trig(a)
        rv = r[idx]
        x, y = rv * cos[idx], rv * sin[idx]
        step = np.hypot(np.diff(x), np.diff(y))
        breaks = np.flatnonzero(step > self.jump)
        starts = np.concatenate(([0], breaks + 1))
        counts = np.diff(np.append(starts, len(x)))
        inf = np.array([np.inf])
        gap_before = np.concatenate((inf, step[breaks]))
        gap_after = np.concatenate((step[breaks], inf))
        rise = rv[breaks + 1] - rv[breaks]  # across each break, from before to after
        rise_before = np.concatenate((inf, -rise))
        rise_after = np.concatenate((rise, inf))
        keep = np.flatnonzero(counts >= self.min_points)
        dropped = 0
        if len(keep) > self.max_clusters:
            dropped = len(keep) - self.max_clusters
            mean_range = np.add.reduceat(rv, starts)[keep] / counts[keep]
            keep = np.sort(keep[np.argsort(mean_range, kind="stable")[: self.max_clusters]])
        starts, counts = starts[keep], counts[keep]
        total = int(counts.sum())
        new_starts = np.cumsum(counts) - counts
        points = np.arange(total) - np.repeat(new_starts - starts, counts)
        return Clusters(
            x[points],
            y[points],
            new_starts,
            counts,
            gap_before[keep],
            gap_after[keep],
            rise_before[keep],
            rise_after[keep],
            dropped,
        )


def _empty() -> Clusters:
    f, i = np.zeros(0, np.float64), np.zeros(0, np.int64)
    return Clusters(f, f, i, i, f, f, f, f, 0)
