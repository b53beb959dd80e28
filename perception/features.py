"""Geometric features of laser clusters, computed for all clusters of a scan at once.

The shape features are in metres (or ratios) and independent of the beam spacing. Two count the
beams (the points of the cluster, and the beams its width spans at its range, from the scan's
mean angular spacing), so the classifier is trained on scans of both the 0.25° UTM-30LX (the
simulator) and the 0.35° recordings. Three describe the cluster's context in its scan: the
distance to the nearest and the second-nearest other leg-sized cluster (a person's other leg is
about 0.3 m away) and that neighbour's width. Per-cluster sums come from `np.add.reduceat` over
the points and the context from one distance matrix of the (at most 256) clusters, so the cost
grows with the number of points, not with a Python loop over clusters.
"""

from __future__ import annotations

import math

import numpy as np

from sli.perception.segmentation import Clusters

FEATURE_NAMES = (
    "range",  # distance of the centroid from the sensor
    "width",  # distance between the first and the last point
    "spread_major",  # standard deviation along the principal axis
    "spread_minor",  # standard deviation across it (0 for a straight line)
    "circle_radius",  # radius of the least-squares circle (capped)
    "circle_residual",  # rms distance of the points from that circle
    "bulge",  # mean distance of the points from their chord, > 0 towards the sensor
    "gap_before",  # distance to the neighbouring point before the cluster (capped)
    "gap_after",  # and after it
    "rise_before",  # how much farther the previous point is than the first (capped at ±2 m)
    "rise_after",  # how much farther the next point is than the last
    "inscribed_mean",  # mean angle first–point–last over the inner points (constant on an arc)
    "inscribed_std",  # its spread
    "path_ratio",  # length of the polyline through the points / width (jaggedness)
    "points",  # number of points
    "expected_beams",  # width / (range x mean beam spacing): the beams a solid cluster would get
    "neighbour_distance",  # centroid distance to the nearest other leg-sized cluster (capped)
    "neighbour2_distance",  # and to the second-nearest one
    "neighbour_width",  # width of the nearest leg-sized cluster (0: none)
)
MAX_RADIUS_M = 1.0  # flat clusters fit huge circles; beyond this they are all "flat"
MAX_GAP_M = 2.0
LEG_WIDTH_M = (0.05, 0.35)  # a cluster this wide may be a leg (or two merged legs)
MAX_NEIGHBOUR_M = 3.0
_PLUS_MINUS = np.array([[1.0], [-1.0]])  # the two eigenvalues: half trace ± root
_NO_NEIGHBOUR = np.array([MAX_NEIGHBOUR_M, MAX_NEIGHBOUR_M, 0.0])


def beam_spacing(angles: np.ndarray) -> float:
    """Mean angular spacing (rad) of a scan's beams, any geometry; 0 without two finite beams."""
    a = np.asarray(angles).ravel()
    if len(a) >= 2 and math.isfinite(a[0]) and math.isfinite(a[-1]):
        return abs(float(a[-1]) - float(a[0])) / (len(a) - 1)
    a = a[np.isfinite(a)].astype(np.float64)
    return float(np.ptp(a)) / (len(a) - 1) if len(a) >= 2 else 0.0


def cluster_features(c: Clusters, angles: np.ndarray) -> np.ndarray:
    """Features [k, len(FEATURE_NAMES)] float32 of the clusters `c` of a scan with beam `angles`."""
    k = len(c)
    if k == 0:
        return np.zeros((0, len(FEATURE_NAMES)), np.float32)
    n = c.counts.astype(np.float64)
    labels = np.arange(k).repeat(c.counts)
    xy = c.xy
    centroids = c.centroids.T  # [2, k]
    uv = xy - centroids.take(labels, axis=1)  # [2, m]: centroid coordinates
    # The first and the last point [2 (x, y), 2 (first, last), k]; the chord between them, whose
    # normal (-dy, dx) points at the sensor.
    ends = np.array((c.starts, c.starts + c.counts - 1))
    end_xy = xy.take(ends, axis=1)
    chord = end_xy[:, 1] - end_xy[:, 0]  # [2, k]: dx, dy
    width = np.hypot(chord[0], chord[1])
    # To the first and to the last point from every point: [2 (x, y), 2 (first, last), m].
    to_ends = end_xy.take(labels, axis=2) - xy[:, None]
    to_first, to_last = to_ends[:, 0], to_ends[:, 1]
    # Every per-point column summed per cluster, in one pass over the points.
    cols = np.empty((9, len(labels)))
    np.multiply(uv, uv, out=cols[0:2])  # uu, vv
    np.multiply(uv[0], uv[1], out=cols[2])  # uv
    np.multiply(cols[0:2], uv, out=cols[3:5])
    cols[3:5] += cols[2] * uv[::-1]  # uu u + uv v, vv v + uv u
    # Distance from the chord, > 0 on the far side: (p - first) . (-dy, dx).
    dist = to_first * (chord.take(labels, axis=1))[::-1]
    np.subtract(dist[0], dist[1], out=cols[5])
    # Inscribed angle first-point-last at the inner points; the end points get 0.
    cross = to_first * to_last[::-1]
    dot = to_first * to_last
    angle = cols[6]
    np.arctan2(cross[0] - cross[1], dot[0] + dot[1], out=angle)
    np.abs(angle, out=angle)
    angle[ends.ravel()] = 0.0
    np.multiply(angle, angle, out=cols[7])
    cols[8] = c.steps
    suu, svv, suv, _, _, dist_sum, angle_sum, angle_sq_sum, path = sums = np.add.reduceat(
        cols, c.starts, axis=1
    )
    # Principal spreads: eigenvalues of the 2x2 covariance, major then minor.
    trace = suu + svv
    half_trace = trace / (2.0 * n)
    root = np.sqrt(((suu - svv) / (2.0 * n)) ** 2 + (suv / n) ** 2)
    spreads = np.sqrt(np.maximum(half_trace + root * _PLUS_MINUS, 0.0))  # [2, k]
    # Algebraic (Kåsa) circle fit in centroid coordinates.
    det = suu * svv - suv * suv
    collinear = det == 0.0  # no circle through them: a flat cluster (no errstate: it is slow)
    safe = np.where(collinear, 1.0, det)
    cubes = sums[3:5]  # su3, sv3
    centre = 0.5 * (cubes * sums[1::-1] - cubes[::-1] * suv) / safe  # [2, k]
    squares = centre * centre
    radius = np.sqrt(squares[0] + squares[1] + trace / n)
    flat = ~(radius <= MAX_RADIUS_M) | collinear  # NaN and inf too
    radius = np.where(flat, MAX_RADIUS_M, radius)
    centre = np.where(flat, 0.0, centre)
    off = uv - centre.take(labels, axis=1)
    off = np.hypot(off[0], off[1]) - radius.take(labels)
    residual = np.sqrt(np.add.reduceat(off * off, c.starts) / n)
    residual = np.where(flat, spreads[1], residual)
    # Towards the sensor when the normal points at it: (-dy, dx) . (-x0, -y0) < 0.
    toward = chord[::-1] * end_xy[:, 0]
    sign = np.where(toward[0] - toward[1] < 0.0, -1.0, 1.0) / np.maximum(width, 1e-9)
    bulge = dist_sum * sign / n
    inner = np.maximum(n - 2.0, 1.0)  # the points between the ends
    a_mean = angle_sum / inner
    a_sq = angle_sq_sum / inner
    out = np.empty((k, len(FEATURE_NAMES)), np.float32)
    out[:, 0] = np.hypot(centroids[0], centroids[1])
    out[:, 1] = width
    out[:, 2:4] = spreads.T
    out[:, 4] = radius
    out[:, 5] = residual
    out[:, 6] = bulge
    # Gaps are >= 0: the lower bound only clips the rises.
    out[:, 7:11] = np.minimum(np.maximum(c.context, -MAX_GAP_M), MAX_GAP_M)
    out[:, 11] = a_mean
    out[:, 12] = np.sqrt(np.maximum(a_sq - a_mean * a_mean, 0.0))
    out[:, 13] = path / np.maximum(width, 1e-3)
    out[:, 14] = c.counts
    spacing = max(beam_spacing(angles), 1e-6)
    out[:, 15] = width / (np.maximum(out[:, 0], 1e-3) * spacing)  # the float32 range, as trained
    _neighbours(centroids, width, out[:, 16:19])
    return out


def _neighbours(centroids: np.ndarray, width: np.ndarray, out: np.ndarray) -> None:
    """Fills `out` [k, 3]: the distance to the nearest and the second-nearest other leg-sized
    cluster (capped at MAX_NEIGHBOUR_M) and the nearest one's width (0 when there is none within
    the cap), from the centroids [2, k]."""
    k = len(width)
    out[:] = _NO_NEIGHBOUR
    leg = ((width >= LEG_WIDTH_M[0]) & (width <= LEG_WIDTH_M[1])).nonzero()[0]
    if k < 2 or not len(leg):
        return
    diff = centroids[:, :, None] - centroids.take(leg, axis=1)[:, None]  # [2, k, leg]
    d = np.hypot(diff[0], diff[1])
    d[leg, np.arange(len(leg))] = np.inf  # a cluster is not its own neighbour
    nearest_leg = d.argmin(1)
    if len(leg) > 1:
        d.partition(1, axis=1)  # nearest, second nearest first
    nearest = np.minimum(d[:, :2], MAX_NEIGHBOUR_M)
    out[:, : nearest.shape[1]] = nearest
    out[:, 2] = np.where(nearest[:, 0] < MAX_NEIGHBOUR_M, width[leg[nearest_leg]], 0.0)
