"""Geometric features of laser clusters, computed for all clusters of a scan at once.

Every feature is in metres (or a ratio) and independent of the beam spacing, so one classifier
serves the 0.25° UTM-30LX, the 0.35° recordings and the 0.36° URG-04LX alike. Per-cluster sums
come from `np.add.reduceat` over the points, so the cost grows with the number of points, not
with a Python loop over clusters.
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
)
MAX_RADIUS_M = 1.0  # flat clusters fit huge circles; beyond this they are all "flat"
MAX_GAP_M = 2.0


def cluster_features(c: Clusters) -> np.ndarray:
    """Features [k, len(FEATURE_NAMES)] float32 of the clusters `c`."""
    k = len(c)
    if k == 0:
        return np.zeros((0, len(FEATURE_NAMES)), np.float32)
    n = c.counts.astype(np.float64)
    labels = c.labels
    cx = np.add.reduceat(c.x, c.starts) / n
    cy = np.add.reduceat(c.y, c.starts) / n
    u, v = c.x - cx[labels], c.y - cy[labels]
    uu, vv, uv = u * u, v * v, u * v
    sums = np.add.reduceat(np.stack([uu, vv, uv, uu * u + uv * v, uv * u + vv * v], 1), c.starts)
    suu, svv, suv, su3, sv3 = sums.T
    # Principal spreads: eigenvalues of the 2x2 covariance.
    half_trace = (suu + svv) / (2.0 * n)
    root = np.sqrt(((suu - svv) / (2.0 * n)) ** 2 + (suv / n) ** 2)
    major = np.sqrt(half_trace + root)
    minor = np.sqrt(np.maximum(half_trace - root, 0.0))
    # Algebraic (Kåsa) circle fit in centroid coordinates.
    det = suu * svv - suv * suv
    with np.errstate(divide="ignore", invalid="ignore"):
        uc = 0.5 * (su3 * svv - sv3 * suv) / det
        vc = 0.5 * (sv3 * suu - su3 * suv) / det
        radius = np.sqrt(uc * uc + vc * vc + (suu + svv) / n)
    flat = ~np.isfinite(radius) | (radius > MAX_RADIUS_M)
    radius = np.where(flat, MAX_RADIUS_M, radius)
    uc, vc = np.where(flat, 0.0, uc), np.where(flat, 0.0, vc)
    off = np.hypot(u - uc[labels], v - vc[labels]) - radius[labels]
    residual = np.sqrt(np.add.reduceat(off * off, c.starts) / n)
    residual = np.where(flat, minor, residual)
    # Chord from the first to the last point; its normal points at the sensor.
    last = c.starts + c.counts - 1
    x0, y0 = c.x[c.starts], c.y[c.starts]
    dx, dy = c.x[last] - x0, c.y[last] - y0
    width = np.hypot(dx, dy)
    nx, ny = -dy, dx
    toward = nx * -x0 + ny * -y0 < 0.0
    sign = np.where(toward, -1.0, 1.0) / np.maximum(width, 1e-9)
    dist = (c.x - x0[labels]) * nx[labels] + (c.y - y0[labels]) * ny[labels]
    bulge = np.add.reduceat(dist, c.starts) * sign / n
    # Inscribed angles at the inner points; the end points get weight 0.
    inner = np.ones(len(c.x))
    inner[c.starts] = 0.0
    inner[last] = 0.0
    ax, ay = x0[labels] - c.x, y0[labels] - c.y
    bx, by = c.x[last][labels] - c.x, c.y[last][labels] - c.y
    angle = np.abs(np.arctan2(ax * by - ay * bx, ax * bx + ay * by))
    inner_n = np.maximum(np.add.reduceat(inner, c.starts), 1.0)
    a_mean = np.add.reduceat(angle * inner, c.starts) / inner_n
    a_sq = np.add.reduceat(angle * angle * inner, c.starts) / inner_n
    step = np.hypot(np.diff(c.x), np.diff(c.y))
    step = np.append(step, 0.0)
    step[last] = 0.0  # no step from one cluster's last point to the next one's first
    path = np.add.reduceat(step, c.starts)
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
    out[:, 9] = np.clip(c.rise_before, -MAX_GAP_M, MAX_GAP_M)
    out[:, 10] = np.clip(c.rise_after, -MAX_GAP_M, MAX_GAP_M)
    out[:, 11] = a_mean
    out[:, 12] = np.sqrt(np.maximum(a_sq - a_mean * a_mean, 0.0))
    out[:, 13] = path / np.maximum(width, 1e-3)
    return out


def centroids(c: Clusters) -> np.ndarray:
    """Cluster centroids [k, 2] in the laser frame."""
    if len(c) == 0:
        return np.zeros((0, 2))
    n = c.counts.astype(np.float64)
    return np.column_stack([np.add.reduceat(c.x, c.starts) / n, np.add.reduceat(c.y, c.starts) / n])
