"""Distances between the points of a small set (legs of a scan, tracks), each pair once."""

from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=64)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False  # shared by every call with n points
    return i, j


def pair_distances(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair i < j of `points` [n, 2], row by row (0-1, 0-2, ..., 1-2, ...), and the
    distance between the two."""
    i, j = _pairs(len(points))
    d = points.take(i, axis=0) - points.take(j, axis=0)
    return i, j, np.hypot(d[:, 0], d[:, 1])
