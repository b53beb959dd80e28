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


def beam_spacing(angles: np.ndarray) -> float:
    """Mean angular spacing (rad) of a scan's beams, any geometry; 0 without two finite beams."""
    a = np.asarray(angles, np.float64).ravel()
    if len(a) >= 2 and np.isfinite(a[0]) and np.isfinite(a[-1]):
        return abs(float(a[-1] - a[0])) / (len(a) - 1)
    a = a[np.isfinite(a)]
    return float(np.ptp(a)) / (len(a) - 1) if len(a) >= 2 else 0.0


def cluster_features(c: Clusters, angles: np.ndarray) -> np.ndarray:
    """Features [k, len(FEATURE_NAMES)] float32 of the clusters `c` of a scan with beam `angles`."""
    k = len(c)
    if k == 0:
        return np.zeros((0, len(FEATURE_NAMES)), np.float32)
    n = c.counts.astype(np.float64)
    labels = c.labels
    cx, cy = c.centroids.T
    u, v = c.x - cx[labels], c.y - cy[labels]
    uu, vv, uv = u * u, v * v, u * v
    # Chord from the first to the last point; its normal points at the sensor.
    last = c.starts + c.counts - 1
    x0, y0 = c.x[c.starts], c.y[c.starts]
    dx, dy = c.x[last] - x0, c.y[last] - y0
    width = np.hypot(dx, dy)
    nx, ny = -dy, dx
    dist = (c.x - x0[labels]) * nx[labels] + (c.y - y0[labels]) * ny[labels]
    # Inscribed angles at the inner points; the end points get weight 0.
    inner = np.ones(len(c.x))
    inner[c.starts] = 0.0
    inner[last] = 0.0
    ax, ay = x0[labels] - c.x, y0[labels] - c.y
    bx, by = c.x[last][labels] - c.x, c.y[last][labels] - c.y
    angle = np.abs(np.arctan2(ax * by - ay * bx, ax * bx + ay * by)) * inner
    step = np.empty(len(c.x))
    step[:-1] = np.hypot(np.diff(c.x), np.diff(c.y))
    step[last] = 0.0  # no step from one cluster's last point to the next one's first
    # Every per-cluster sum in one pass over the points.
    cubes = (uu * u + uv * v, uv * u + vv * v)
    columns = (uu, vv, uv, *cubes, dist, inner, angle, angle * angle, step)
    sums = np.add.reduceat(np.column_stack(columns), c.starts)
    suu, svv, suv, su3, sv3, dist_sum, inner_n, angle_sum, angle_sq_sum, path = sums.T
    # Principal spreads: eigenvalues of the 2x2 covariance.
    half_trace = (suu + svv) / (2.0 * n)
    root = np.sqrt(((suu - svv) / (2.0 * n)) ** 2 + (suv / n) ** 2)
    major = np.sqrt(half_trace + root)
    minor = np.sqrt(np.maximum(half_trace - root, 0.0))
    # Algebraic (Kåsa) circle fit in centroid coordinates.
    det = suu * svv - suv * suv
    collinear = det == 0.0  # no circle through them: a flat cluster (no errstate: it is slow)
    safe = np.where(collinear, 1.0, det)
    uc = 0.5 * (su3 * svv - sv3 * suv) / safe
    vc = 0.5 * (sv3 * suu - su3 * suv) / safe
    radius = np.sqrt(uc * uc + vc * vc + (suu + svv) / n)
    flat = collinear | ~np.isfinite(radius) | (radius > MAX_RADIUS_M)
    radius = np.where(flat, MAX_RADIUS_M, radius)
    uc, vc = np.where(flat, 0.0, uc), np.where(flat, 0.0, vc)
    off = np.hypot(u - uc[labels], v - vc[labels]) - radius[labels]
    residual = np.sqrt(np.add.reduceat(off * off, c.starts) / n)
    residual = np.where(flat, minor, residual)
    toward = nx * -x0 + ny * -y0 < 0.0
    sign = np.where(toward, -1.0, 1.0) / np.maximum(width, 1e-9)
    bulge = dist_sum * sign / n
    inner_n = np.maximum(inner_n, 1.0)
    a_mean = angle_sum / inner_n
    a_sq = angle_sq_sum / inner_n
    out = np.empty((k, len(FEATURE_NAMES)), np.float32)
    out[:, 0] = np.hypot(cx, cy)
    out[:, 1] = width
    out[:, 2] = major
    out[:, 3] = minor
    out[:, 4] = radius
    out[:, 5] = residual
    out[:, 6] = bulge
    out[:, 7] = np.minimum(c.gap_before, MAX_GAP_M)
    out[:, 8] = np.minimum(c.gap_after, MAX_GAP_M)
    out[:, 9] = np.minimum(np.maximum(c.rise_before, -MAX_GAP_M), MAX_GAP_M)
    out[:, 10] = np.minimum(np.maximum(c.rise_after, -MAX_GAP_M), MAX_GAP_M)
    out[:, 11] = a_mean
    out[:, 12] = np.sqrt(np.maximum(a_sq - a_mean * a_mean, 0.0))
    out[:, 13] = path / np.maximum(width, 1e-3)
    out[:, 14] = c.counts
    spacing = max(beam_spacing(angles), 1e-6)
    out[:, 15] = width / (np.maximum(out[:, 0], 1e-3) * spacing)
    out[:, 16:19] = _neighbours(cx, cy, width)
    return out


def _neighbours(cx: np.ndarray, cy: np.ndarray, width: np.ndarray) -> np.ndarray:
    """[k, 3]: distance to the nearest and the second-nearest other leg-sized cluster (capped at
    MAX_NEIGHBOUR_M) and the nearest one's width (0 when there is none within the cap)."""
    k = len(cx)
    out = np.zeros((k, 3))
    out[:, :2] = MAX_NEIGHBOUR_M
    leg = np.flatnonzero((width >= LEG_WIDTH_M[0]) & (width <= LEG_WIDTH_M[1]))
    if k < 2 or not len(leg):
        return out
    d = np.hypot(cx[:, None] - cx[leg][None], cy[:, None] - cy[leg][None])  # [k, leg]
    d[leg, np.arange(len(leg))] = np.inf  # a cluster is not its own neighbour
    two = np.partition(d, 1, axis=1)[:, :2] if d.shape[1] > 1 else d  # nearest, second
    nearest = np.minimum(two, MAX_NEIGHBOUR_M)
    out[:, : nearest.shape[1]] = nearest
    out[:, 2] = np.where(nearest[:, 0] < MAX_NEIGHBOUR_M, width[leg[d.argmin(1)]], 0.0)
    return out
