"""Split a laser scan into clusters of neighbouring points (jump distance, minimum size).

Works on any beam geometry: only the valid beams (finite, positive range up to `max_range`)
become points, and two consecutive points belong to one cluster when they are closer than
`jump` metres. Invalid beams between two points neither split nor join a cluster: the distance
of the points decides. At most `max_clusters` clusters are kept (the nearest ones) so that a
pathological scan costs a bounded time; `Clusters.dropped` counts the rest.

The points are kept as coordinate rows ([2, m]: x, then y) so that the per-point arithmetic of
the features runs on contiguous arrays; a scan costs a fixed few dozen numpy calls.
"""

from __future__ import annotations

import sys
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

    xy: np.ndarray  # [2, m] float64: the points' x, then their y
    steps: np.ndarray  # [m] distance from each point to the next one of its cluster (0: last)
    starts: np.ndarray  # [k] int64
    counts: np.ndarray  # [k] int64
    centroids: np.ndarray  # [k, 2] float64 (the features and the legs share them)
    # [k, 4]: the distance to the previous and to the next point of the scan, the range of the
    # previous point minus the first one's and of the next point minus the last one's (inf: none)
    context: np.ndarray
    dropped: int  # clusters left out by the cap

    def __len__(self) -> int:
        return len(self.starts)


class _Beams:
    """Unit vectors [2, n] of the last beam geometry seen (scans of one sensor share their
    angles) and which of its angles are finite (None: all)."""

    def __init__(self) -> None:
        # The angles as given (often float32), by their bytes: comparing those costs a tenth of
        # comparing the values, and NaN angles then match too.
        self._key = ("", b"")
        self.directions = np.zeros((2, 0))
        self.finite: np.ndarray | None = None

    def update(self, angles: np.ndarray) -> None:
        key = (angles.dtype.str, angles.tobytes())
        if key != self._key:
            self._key = key
            a = angles.astype(np.float64)
            self.directions = np.array((np.cos(a), np.sin(a)))
            finite = np.isfinite(a)
            self.finite = None if finite.all() else finite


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
        # `r <= _upper` is false for NaN and inf too, so one comparison checks finiteness
        self._upper = min(self.max_range, sys.float_info.max)
        self._beams = _Beams()

    def __call__(self, ranges: np.ndarray, angles: np.ndarray) -> Clusters:
        r = np.asarray(ranges, np.float64).ravel()
        a = np.asarray(angles).ravel()
        if len(r) != len(a):
            raise ValueError(f"scan has {len(r)} ranges but {len(a)} angles")
        beams = self._beams
        beams.update(a)
        valid = (r > 0.0) & (r <= self._upper)
        if beams.finite is not None:
            valid &= beams.finite
        idx = valid.nonzero()[0]
        if len(idx) < self.min_points:
            return _empty()
        rv = r[idx]
        xy = beams.directions.take(idx, axis=1) * rv
        d = xy[:, 1:] - xy[:, :-1]
        step = np.hypot(d[0], d[1])
        breaks = (step > self.jump).nonzero()[0]
        bounds = np.empty(len(breaks) + 2, np.int64)  # last point of each cluster
        bounds[0], bounds[1:-1], bounds[-1] = -1, breaks, len(rv) - 1
        counts = bounds[1:] - bounds[:-1]
        # Per cluster: gap before, gap after, rise before, rise after (inf: the scan's ends).
        context = np.empty((4, len(counts)))
        context[::2, 0] = context[1::2, -1] = np.inf  # np.full is a Python function
        context[0, 1:] = context[1, :-1] = step[breaks]
        rise = rv[breaks + 1] - rv[breaks]  # across each break, from before to after
        context[2, 1:] = -rise
        context[3, :-1] = rise
        kept = counts >= self.min_points
        keep = kept.nonzero()[0]
        dropped = 0
        if len(keep) > self.max_clusters:
            dropped = len(keep) - self.max_clusters
            mean_range = np.add.reduceat(rv, bounds[:-1] + 1)[keep] / counts[keep]
            keep = np.sort(keep[np.argsort(mean_range, kind="stable")[: self.max_clusters]])
            kept = np.zeros(len(counts), bool)
            kept[keep] = True
        points = kept.repeat(counts).nonzero()[0]
        steps = np.zeros(len(rv))
        steps[:-1] = step
        steps[breaks] = 0.0  # every cluster ends at a break or at the scan's last point
        counts = counts[keep]
        starts = counts.cumsum() - counts
        xy = xy.take(points, axis=1)
        centroids = np.add.reduceat(xy, starts, axis=1) / counts
        return Clusters(
            xy, steps[points], starts, counts, centroids.T, context.take(keep, axis=1).T, dropped
        )


def _empty() -> Clusters:
    f, i = np.zeros(0, np.float64), np.zeros(0, np.int64)
    return Clusters(np.zeros((2, 0)), f, i, i, np.zeros((0, 2)), np.zeros((0, 4)), 0)
